"""Shared test set-up: one thread per library (2 shared cores), offline model hubs, data paths."""

import os

# Before numpy / torch / sklearn are imported anywhere: on 2 shared cores, two threads per
# library ran 20-100x slower.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

import contextlib  # noqa: E402
import shutil  # noqa: E402
import signal  # noqa: E402
import threading  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO_ROOT.parent / "shared" / "data"


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: end-to-end episodes (still run by CI)")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


@pytest.fixture(scope="session")
def real_rgbd_dir() -> Path:
    """../shared/data/real-rgbd (real sensor frames); CI lays shared/ beside the clone."""
    path = SHARED_DATA / "real-rgbd"
    if not path.is_dir():
        pytest.skip(f"real RGB-D frames not found at {path} (shared/ must sit beside the clone)")
    return path


@pytest.fixture(scope="module")
def browser():
    """Headless Debian chromium driven by Playwright (Playwright's own browser download is unreachable)."""
    sync_api = pytest.importorskip(
        "playwright.sync_api", reason="playwright is not installed (pyproject dev)"
    )
    executable = shutil.which("chromium")
    if executable is None:
        pytest.skip("Debian's chromium is not installed (scripts/setup installs it with apt-get)")
    playwright = sync_api.sync_playwright().start()
    browser = playwright.chromium.launch(executable_path=executable, headless=True, args=["--no-sandbox"])
    yield browser
    browser.close()
    playwright.stop()


BROWSER_TEST_LIMIT_S = 600  # the browser tests take 5-60 s here; an episode is part of some


def descendant_pids(pid: int) -> list[int]:
    """The processes under pid (children, their children, ...), from /proc."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # the process ended while we looked
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, frontier = [], [pid]
    while frontier:
        frontier = [child for parent in frontier for child in children.get(parent, [])]
        found += frontier
    return found


@pytest.fixture(autouse=True)
def browser_deadline(request):
    """A test that uses the browser fails, rather than hangs the suite, when the browser stops
    answering: page.evaluate has no timeout, and once in many runs chromium's renderer and
    Playwright's driver spun for 12-16 minutes with no Playwright timeout firing. A signal in the
    main thread did not end it (the Python code it interrupts runs inside Playwright's event loop,
    which catches and logs what a callback raises), so a timer thread kills the processes under
    this one (Playwright's driver and the browser it started): the main thread's wait then ends
    with Playwright's "connection closed" error."""
    if "browser" not in request.fixturenames:
        yield
        return

    expired = threading.Event()

    def expire():
        expired.set()
        for pid in descendant_pids(os.getpid()):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)

    timer = threading.Timer(BROWSER_TEST_LIMIT_S, expire)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
    if expired.is_set():
        pytest.fail(
            f"{request.node.name}: no answer from the browser within {BROWSER_TEST_LIMIT_S} s; "
            "its processes were killed"
        )
