"""Stage diagnostics without an episode: each stage right or wrong as asked (first_failed_stage's
tests, a random baseline's episode, the benchmark's bookkeeping)."""

from ram_drake.evaluation.diagnostics import (
    ExecutionDiagnostics,
    GraspDiagnostics,
    LiftingDiagnostics,
    MotionDiagnostics,
    PerceptionDiagnostics,
    RetrievalDiagnostics,
    TransferDiagnostics,
)


def perceived_stages(
    task_match=True,
    dtm_ok=True,
    dir2d_ok=True,
    c3d_ok=True,
    dir3d_ok=True,
    lifted=True,
    retrieved=True,
    dtm=None,
    task="open the drawer",
) -> PerceptionDiagnostics:
    """Perception diagnostics of a drawer handle: retrieval (None throughout when not retrieved, as
    for the random baseline), transfer (DTM dtm px, default 0 or 20 as dtm_ok says) and lifting
    (left out when not lifted) right or wrong as the flags say."""
    retrieval = RetrievalDiagnostics(None, None, None, None, None)
    if retrieved:
        retrieval = RetrievalDiagnostics("r0", task, "drawer", task_match, True)
    dtm = (0.0 if dtm_ok else 20.0) if dtm is None else dtm
    lifting = LiftingDiagnostics("handle")
    if lifted:
        lifting = LiftingDiagnostics(
            "handle", 0.0 if c3d_ok else 0.1, c3d_ok, 0.0 if dir3d_ok else 90.0, dir3d_ok, (0, 0, 1)
        )
    return PerceptionDiagnostics(
        retrieval, TransferDiagnostics("handle", dtm, dtm, dtm_ok, 0.0, dir2d_ok, None), lifting
    )


def executed(
    found=True, on_part=True, phase="done", post_contact=True, success=False
) -> ExecutionDiagnostics:
    """Execution diagnostics: a grasp found (on the part or not) or none, the motion's end."""
    grasp = GraspDiagnostics(True, True, on_part=on_part) if found else GraspDiagnostics(False, None)
    return ExecutionDiagnostics(grasp, MotionDiagnostics(phase, "", success, post_contact, None))
