<!-- salad_dressing: a template; hwm.sim.scene substitutes $name (the task's object name, e.g. salad_dressing_1). -->
<mujoco model="salad_dressing">
  <worldbody>
    <body name="$name">
      <freejoint name="$name"/>
      <geom name="$name" type="cylinder" size="0.024 0.0525" rgba="0.32 0.66 0.22 1" mass="0.12" condim="4"
            friction="1 0.01 0.001"/>
      <geom name="${name}_cap" type="cylinder" pos="0 0 0.0525" size="0.011 0.006" rgba="0.95 0.95 0.95 1"
            contype="0" conaffinity="0" mass="0"/>
    </body>
  </worldbody>
</mujoco>
