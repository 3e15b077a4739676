# cluttered hall with boxes and a partition with an 800 mm gap; goal 20 body lengths away
name: clutter
map: clutter.yaml
description: "cluttered hall with boxes and a partition with an 800 mm gap; goal 20 body lengths away"
start: {x_mm: 800, y_mm: 800, theta_deg: 0}
goal: {x_mm: 13000, y_mm: 8000}
