<!-- alphabet_soup: a template; hwm.sim.scene substitutes $name (the task's object name, e.g. alphabet_soup_1). -->
<mujoco model="alphabet_soup">
  <worldbody>
    <body name="$name">
      <freejoint name="$name"/>
      <geom name="$name" type="cylinder" size="0.03 0.0375" rgba="0.86 0.14 0.12 1" mass="0.15" condim="4"
            friction="1 0.01 0.001"/>
      <geom name="${name}_label" type="cylinder" size="0.0305 0.015" rgba="0.97 0.95 0.9 1"
            contype="0" conaffinity="0" mass="0"/>
    </body>
  </worldbody>
</mujoco>
