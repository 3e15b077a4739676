# three rooms and a hall, 800 mm doorways, furniture; goal 12 body lengths away
name: rooms
map: rooms.yaml
description: "three rooms and a hall, 800 mm doorways, furniture; goal 12 body lengths away"
start: {x_mm: 2000, y_mm: 800, theta_deg: 90}
goal: {x_mm: 10000, y_mm: 7000}
