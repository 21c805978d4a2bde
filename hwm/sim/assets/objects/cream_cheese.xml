<!-- cream_cheese: a template; hwm.sim.scene substitutes $name (the task's object name, e.g. cream_cheese_1). -->
<mujoco model="cream_cheese">
  <worldbody>
    <body name="$name">
      <freejoint name="$name"/>
      <geom name="$name" type="box" size="0.035 0.025 0.015" rgba="0.72 0.84 0.97 1" mass="0.08" condim="4"
            friction="1 0.01 0.001"/>
    </body>
  </worldbody>
</mujoco>
