# Built-in scenes. World frame: table top at z = 0, +x away from the agent-view camera ("back"),
# +y to the left. Each fixture is a template in fixtures/<class>.xml placed at pos [x, y] with a
# yaw; instance n names its regions (cabinet_top_n, drawer_n, basket_n, wooden_tray_n).
# spawn: table rectangles [x_min, x_max, y_min, y_max] (object centres) where movable objects may
# start, clear of the fixtures and of the open drawer's sweep.

fixture_classes:  # region name prefix -> kind (surface, container or drawer)
  cabinet: {cabinet_top: surface, drawer: drawer}
  basket: {basket: container}
  wooden_tray: {wooden_tray: surface}

scenes:
  cabinet:
    fixtures:
      - {class: cabinet, n: 1, pos: [0.20, 0.16], yaw: 0.0}
    spawn:
      - [-0.27, 0.27, -0.35, -0.08]
  basket:
    fixtures:
      - {class: basket, n: 1, pos: [0.16, 0.17], yaw: 0.0}
    spawn:
      - [-0.27, 0.27, -0.35, -0.07]
      - [-0.27, -0.12, -0.07, 0.30]
  tray_pantry:
    fixtures:
      - {class: wooden_tray, n: 1, pos: [0.14, 0.16], yaw: 0.0}
    spawn:
      - [-0.27, 0.27, -0.35, -0.07]
      - [-0.27, -0.12, -0.07, 0.30]
  tray_bowls:
    fixtures:
      - {class: wooden_tray, n: 1, pos: [0.14, 0.16], yaw: 0.0}
    spawn:
      - [-0.27, 0.27, -0.35, -0.07]
      - [-0.27, -0.12, -0.07, 0.30]
