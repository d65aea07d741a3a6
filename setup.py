"""Build the electromagnet actuator plugin against the headers and library in the mujoco wheel.

The plugin is an ordinary shared library, built as a setuptools extension so that both
``pip install .`` and ``pip install -e .`` compile it.  It links to ``libmujoco.so.<version>``
by soname; at run time ``import twin`` imports mujoco first, which has already loaded that
library, and then asks MuJoCo to load the plugin.
"""

from pathlib import Path

import mujoco
from setuptools import Extension, setup

MUJOCO_DIR = Path(mujoco.__file__).parent
LIBMUJOCO = f"libmujoco.so.{mujoco.__version__}"

if not (MUJOCO_DIR / LIBMUJOCO).exists():
    raise RuntimeError(f"{LIBMUJOCO} not found in {MUJOCO_DIR}: the mujoco wheel is incomplete")

setup(
    ext_modules=[
        Extension(
            "maglev.twin._electromagnet",
            sources=["twin/plugin/electromagnet.c"],
            include_dirs=[str(MUJOCO_DIR / "include")],
            library_dirs=[str(MUJOCO_DIR)],
            libraries=[f":{LIBMUJOCO}"],
            runtime_library_dirs=["$ORIGIN/../../mujoco"],
            extra_compile_args=["-std=c11", "-O2", "-Wall", "-Wextra", "-Werror"],
            py_limited_api=False,
        )
    ]
)
