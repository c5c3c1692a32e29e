"""mhri-replay: offline analysis and replay of multi-party human-robot interaction logs.

``import mhri_replay as mr`` is the Python API (docs/python.md; ``mhri_replay.api``):
``mr.open_log``, ``mr.open_logs``, ``mr.evaluate``, ``mr.replay``, ``mr.show``,
``mr.import_bag``, and ``mr.MhriError``, the one error they raise. They are loaded when
first used, so that importing the package (and ``mhri-replay --help``) pays for neither
torch nor rerun.
"""

__version__ = "0.1.0"

_API = (
    "Evaluation",
    "Log",
    "MhriError",
    "evaluate",
    "import_bag",
    "open_log",
    "open_logs",
    "replay",
    "show",
)
__all__ = ["__version__", *_API]


def __getattr__(name: str):
    # PEP 562: the API module is imported on first use. By name, so that the layers
    # below (which import __version__ from here) do not depend on the API above them.
    if name in _API:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.api"), name)
    raise AttributeError(f"module 'mhri_replay' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])
