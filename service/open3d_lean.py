"""open3d, imported without the plotting front end that its package imports for every user.

`import open3d` runs `open3d.visualization`, which imports `draw_plotly`, and that module imports
plotly and Dash (with Flask and Werkzeug): about 480 Python modules and 30 MiB of a process that
never draws (measured: open3d 0.20, RSS 172 -> 142 MiB for the import, 743 -> 260 modules).
Here `draw_plotly` is registered first as a stand-in, so the package's `from .draw_plotly
import ...` takes it; its functions refuse with a clear error if anything calls them. Every
geometry and registration kernel the service uses is open3d's own, unchanged.

Import open3d through this module (`from service.open3d_lean import o3d`). Where open3d was
already imported in the process (a test, a training script), that import is the one used.
"""

from __future__ import annotations

import sys
import types
from typing import Any, NoReturn

PLOTTING = "open3d.visualization.draw_plotly"


def _not_loaded(name: str) -> Any:
    if name.startswith("__"):  # the import system's and inspect's questions: a plain module
        raise AttributeError(name)

    def refuse(*args: object, **kwargs: object) -> NoReturn:
        raise RuntimeError(
            f"open3d.visualization.{name} is not available in the service: open3d was imported "
            "without its plotly and Dash front end (service.open3d_lean)"
        )

    return refuse


def _stand_in() -> types.ModuleType:
    module = types.ModuleType(PLOTTING, "Stand-in for open3d's plotly drawing: not loaded.")
    # Whatever name the package imports from it (PEP 562), a function that refuses.
    module.__getattr__ = _not_loaded  # type: ignore[method-assign]
    return module


if "open3d" not in sys.modules and PLOTTING not in sys.modules:
    sys.modules[PLOTTING] = _stand_in()

import open3d as o3d  # noqa: E402

__all__ = ["o3d"]
