# three robots whose routes cross in the middle of a lobby (map floor.yaml, 6 m square,
# four columns): alpha west to east, beta south to north, gamma north-west to south-east;
# their crossings lie within 500 mm of each other. start_after_s: when each may start
# (simulated s) unless a schedule says otherwise (snakectl scenario fleet --schedule).
# Chosen on the three plans so that their straight bodies keep 345 mm apart (twice the
# p99 tracking error of config/fleet.toml, 122.5 mm, plus 100 mm) even with each robot
# 5 % late; without them (all at 0) the plans' bodies cross through each other.
name: crossing
map: floor.yaml
description: "three robots crossing a lobby: west-east, south-north, north-west to south-east"
margin_mm: 100
robots:
  - name: alpha
    start: {x_mm: 700, y_mm: 3000, theta_deg: 0}
    goal: {x_mm: 5300, y_mm: 3000}
    start_after_s: 0
  - name: beta
    start: {x_mm: 3000, y_mm: 700, theta_deg: 90}
    goal: {x_mm: 3000, y_mm: 5300}
    start_after_s: 45
  - name: gamma
    start: {x_mm: 700, y_mm: 3800, theta_deg: -21.4}
    goal: {x_mm: 5300, y_mm: 2000}
    start_after_s: 85
