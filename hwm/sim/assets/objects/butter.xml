<!-- butter: a template; hwm.sim.scene substitutes $name (the task's object name, e.g. butter_1). -->
<mujoco model="butter">
  <worldbody>
    <body name="$name">
      <freejoint name="$name"/>
      <geom name="$name" type="box" size="0.0325 0.0225 0.0175" rgba="0.98 0.86 0.3 1" mass="0.08" condim="4"
            friction="1 0.01 0.001"/>
    </body>
  </worldbody>
</mujoco>
