<!-- chocolate_pudding: a template; hwm.sim.scene substitutes $name (the task's object name, e.g. chocolate_pudding_1). -->
<mujoco model="chocolate_pudding">
  <worldbody>
    <body name="$name">
      <freejoint name="$name"/>
      <geom name="$name" type="box" size="0.0275 0.0225 0.025" rgba="0.42 0.22 0.08 1" mass="0.1" condim="4"
            friction="1 0.01 0.001"/>
    </body>
  </worldbody>
</mujoco>
