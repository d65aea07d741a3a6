"""Physics step of the plugin model against the same model with a plain MuJoCo actuator.

The plain model swaps the plugin actuator for a built-in ``general`` actuator with the same
activation dynamics (a first-order filter with the coil's time constant) and a fixed gain, so
both models integrate one activation and apply one force; the ratio isolates the plugin's
cost.  Both start levitating in equilibrium and are reset every ``CHUNK`` steps, so neither
reaches a contact (the plugin's equilibrium is unstable; 0.2 s keeps it within 1e-10 m).

Run: ``python -m benchmarks.bench_plugin``.
"""

from __future__ import annotations

import re

import mujoco

from benchmarks.common import machine, median_seconds
from maglev import twin

CHUNK = 200
CHUNKS = 50


def plain_model() -> mujoco.MjModel:
    xml = twin.MODEL_PATH.read_text()
    xml = re.sub(r"<extension>.*?</extension>", "", xml, flags=re.S)
    xml = re.sub(
        r"<actuator>.*?</actuator>",
        '<actuator><general name="coil" joint="gap" dyntype="filter" dynprm="0.0375" '
        'gaintype="fixed" gainprm="-1" ctrlrange="-24 24"/></actuator>',
        xml,
        flags=re.S,
    )
    return mujoco.MjModel.from_xml_string(xml)


def steps_per_second(model: mujoco.MjModel, qpos: float, act: float, ctrl: float) -> float:
    data = mujoco.MjData(model)

    def run():
        for _ in range(CHUNKS):
            data.qpos[0], data.qvel[0], data.act[0], data.ctrl[0] = qpos, 0.0, act, ctrl
            mujoco.mj_step(model, data, CHUNK)

    return CHUNK * CHUNKS / median_seconds(run)


def main() -> dict:
    plugin_model = twin.load_model()
    params = twin.PlantParams.from_model(plugin_model)
    current = params.equilibrium_current_A(0.006)
    plugin = steps_per_second(plugin_model, 0.006, current, params.resistance_ohm * current)
    weight = params.mass_kg * params.gravity_m_s2
    plain = steps_per_second(plain_model(), 0.006, weight, weight)
    result = {"plugin_steps_per_s": plugin, "plain_steps_per_s": plain, "ratio": plain / plugin}
    print(f"machine: {machine()}, mujoco {mujoco.__version__}, {plugin_model.opt.timestep * 1e3:g} ms RK4 step")
    print(f"plugin model: {plugin:,.0f} steps/s")
    print(f"plain model:  {plain:,.0f} steps/s")
    print(f"plugin step cost / plain step cost = {result['ratio']:.3f} (target ≤ 1.3)")
    return result


if __name__ == "__main__":
    main()
