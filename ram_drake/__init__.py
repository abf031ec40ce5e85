"""ram_drake: retrieval-based affordance transfer (RAM) for robot manipulation, as a Drake diagram."""

import os
import sys

__version__ = "0.1.0"

# torch's CUDA wheels pull in triton, a GPU kernel compiler that ram_drake never uses (its torch
# models run eagerly). transformers makes torch probe for it with `import triton`, and importing
# triton's LLVM after Drake's VTK renderer has loaded Mesa's LLVM crashes the process
# (segmentation fault). Marking it absent makes the probe answer "no triton" instead. Set
# RAM_DRAKE_ALLOW_TRITON=1 to keep triton importable (e.g. for torch.compile on a GPU).
if os.environ.get("RAM_DRAKE_ALLOW_TRITON") != "1":
    sys.modules.setdefault("triton", None)
