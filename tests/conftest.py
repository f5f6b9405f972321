import os
import signal

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    # A shell starts a background job (`make test &`, nohup) with SIGINT ignored, and an
    # ignored signal stays ignored across exec: the commands the Ctrl-C tests interrupt
    # would never see it. A handler is reset to the default on exec, so set one here.
    signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_report_header() -> str:
    """Which pymunk the run imports: the fast physics path is verified per release
    (``tests/shepherd2d/test_physics_io.py``), so a run against another one must say so."""
    import pymunk

    return f"pymunk {pymunk.version} from {pymunk.__file__}"
