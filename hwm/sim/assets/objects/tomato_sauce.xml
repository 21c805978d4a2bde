<!-- tomato_sauce: a template; hwm.sim.scene substitutes $name (the task's object name, e.g. tomato_sauce_1). -->
<mujoco model="tomato_sauce">
  <worldbody>
    <body name="$name">
      <freejoint name="$name"/>
      <geom name="$name" type="cylinder" size="0.026 0.045" rgba="0.96 0.48 0.08 1" mass="0.15" condim="4"
            friction="1 0.01 0.001"/>
      <geom name="${name}_cap" type="cylinder" pos="0 0 0.045" size="0.012 0.004" rgba="0.1 0.5 0.15 1"
            contype="0" conaffinity="0" mass="0"/>
    </body>
  </worldbody>
</mujoco>
