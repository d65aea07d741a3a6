"""The Quanser MAGLEV plant, as the hardware presents it.

Importing this package loads the electromagnet actuator plugin into MuJoCo, so that
``mujoco.MjModel.from_xml_path("models/maglev.xml")`` works afterwards.
"""

if __name__ != "maglev.twin":  # the checkout's folder imported by its own name: a second copy of every class
    raise ImportError(f"import maglev.twin, not {__name__}: the folder twin/ is maglev.twin")

import importlib.machinery
from pathlib import Path

import mujoco

_PACKAGE_DIR = Path(__file__).parent


def _plugin_library() -> Path:
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        candidate = _PACKAGE_DIR / f"_electromagnet{suffix}"
        if candidate.exists():
            return candidate
    raise ImportError(
        f"the electromagnet plugin is not built in {_PACKAGE_DIR}: "
        "reinstall the package (pip install -e . or pip install .) to compile it"
    )


mujoco.mj_loadPluginLibrary(str(_plugin_library()))

from maglev.twin.model import MODEL_PATH, load_model  # noqa: E402
from maglev.twin.params import PlantParams  # noqa: E402
from maglev.twin.plant import Plant, PlantStatus  # noqa: E402
from maglev.twin.quantities import QUANTITIES, Quantity, quantity  # noqa: E402
from maglev.twin.sensor import CurrentSensor, PositionSensor, SensorParams  # noqa: E402

__all__ = [
    "MODEL_PATH",
    "QUANTITIES",
    "CurrentSensor",
    "Plant",
    "PlantParams",
    "PlantStatus",
    "PositionSensor",
    "Quantity",
    "SensorParams",
    "load_model",
    "quantity",
]
