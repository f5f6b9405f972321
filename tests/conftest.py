import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")


def pytest_report_header() -> str:
    """Which pymunk the run imports: the fast physics path is verified per release
    (``tests/shepherd2d/test_physics_io.py``), so a run against another one must say so."""
    import pymunk

    return f"pymunk {pymunk.version} from {pymunk.__file__}"
