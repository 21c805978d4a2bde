<!-- black_bowl: a template; hwm.sim.scene substitutes $name (the task's object name, e.g. black_bowl_1). -->
<mujoco model="black_bowl">
  <worldbody>
    <body name="$name">
      <freejoint name="$name"/>
      <geom name="$name" type="cylinder" size="0.042 0.02" rgba="0.07 0.07 0.08 1" mass="0.12" condim="4"
            friction="1 0.01 0.001"/>
      <geom name="${name}_inside" type="cylinder" pos="0 0 0.02" size="0.034 0.0006" rgba="0.22 0.22 0.24 1"
            contype="0" conaffinity="0" mass="0"/>
    </body>
  </worldbody>
</mujoco>
