<!--
  Quanser MAGLEV: a 1-inch steel ball levitated under an electromagnet.

  Coordinates: world z up, metres.  The magnet face is at z = 0.1.  The ball rides one slide
  joint, "gap", whose axis points down and whose ref is the rest position, so that
  qpos["gap"] is the air gap x_b between the magnet face and the top of the ball (positive
  downward, Quanser's convention).  The ball rests on the post at x_b = 14 mm and meets the
  magnet face at x_b = 0, both through MuJoCo contacts.

  The plant's constants are here and only here: the ball's mass and radius in its geom, g in
  <option>, the coil and force constants in the electromagnet's <config> (Quanser's values;
  see twin/params.py for the paper's Table 1 typos).  Python reads them back by name.

  Physics: RK4 at 1 ms, one step per 1 kHz control period (two at 500 Hz).  Between contacts
  the dynamics are smooth and slow for that step: the coil's 37.5 ms and the ball's unstable
  57 rad/s pole give h/tau_c = 2.7 % and omega*h = 5.7 %, where RK4's local error (~x^5/120)
  is below 1e-8; free fall (constant acceleration) and the coil's step response are integrated
  to round-off.  Semi-implicit Euler costs a quarter as much per step but needs h = 0.05 ms
  for 0.1 % on a 50 ms free fall (its error is h/t), four times RK4's cost here.
  tests/test_model.py::test_timestep_convergence shows that halving the step changes a
  50 ms open-loop flight and coil transient by far less than one ADC count (13.8 µm).
  Contacts: solref timeconst 2 ms (the 2h MuJoCo recommends as the stiffest), so
  the ball resting on the post sinks in by 2 µm, not the 0.2 mm of MuJoCo's default 20 ms.
-->
<mujoco model="quanser_maglev">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81"/>

  <extension>
    <plugin plugin="maglev.electromagnet">
      <instance name="electromagnet">
        <config key="Km" value="6.5308e-5"/>  <!-- N·m²/A² (Table 1 prints µN·m²/A²: a typo) -->
        <config key="L" value="0.4125"/>      <!-- H -->
        <config key="Rc" value="10"/>         <!-- Ω, coil -->
        <config key="Rs" value="1"/>          <!-- Ω, current-sense resistor in series -->
        <config key="min_gap" value="0.0005"/> <!-- m: force held at its 0.5 mm value below -->
      </instance>
    </plugin>
  </extension>

  <default>
    <geom condim="1" solref="0.002 1" solimp="0.95 0.99 0.0001"/>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>

  <asset>
    <material name="steel" rgba="0.75 0.75 0.78 1" specular="0.9" shininess="0.9"/>
    <material name="core" rgba="0.35 0.35 0.38 1"/>
    <material name="copper" rgba="0.72 0.45 0.20 1"/>
    <material name="post" rgba="0.08 0.08 0.08 1"/>
  </asset>

  <worldbody>
    <light pos="0.1 -0.2 0.3" dir="-0.3 0.6 -0.6"/>
    <camera name="front" pos="0 -0.25 0.075" xyaxes="1 0 0 0 0 1"/>
    <!-- electromagnet: steel core (the pole face the ball can strike) inside the coil -->
    <geom name="core" type="cylinder" size="0.008 0.025" pos="0 0 0.125" material="core"/>
    <geom name="coil" class="visual" type="cylinder" size="0.032 0.022" pos="0 0 0.128"
          material="copper"/>
    <!-- post: the ball rests on its top at x_b = 14 mm -->
    <geom name="post" type="cylinder" size="0.006 0.0303" pos="0 0 0.0303" material="post"/>
    <body name="ball" pos="0 0 0.0733">
      <joint name="gap" type="slide" axis="0 0 -1" ref="0.014" damping="0"/>
      <geom name="ball" type="sphere" size="0.0127" mass="0.068" material="steel"/>
    </body>
  </worldbody>

  <actuator>
    <plugin name="coil" plugin="maglev.electromagnet" instance="electromagnet" joint="gap"
            actdim="1" ctrlrange="-24 24"/>
  </actuator>
</mujoco>
