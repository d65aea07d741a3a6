"""controllers/ imports no MuJoCo: a controller sees numbers, so it could drive the real plant."""

import subprocess
import sys


def test_controllers_do_not_import_mujoco():
    code = ("import sys, controllers.blocks, controllers.base, controllers.current, controllers.piv, "
            "controllers.eimc, controllers.imc, controllers.linear; "
            "assert 'mujoco' not in sys.modules, 'mujoco imported'; "
            "assert 'twin' not in sys.modules, 'twin imported'")
    subprocess.run([sys.executable, "-c", code], check=True)
