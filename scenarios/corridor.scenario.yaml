# winding 800 mm corridor, four right-angle corners in 1100 mm junctions, into a small room
name: corridor
map: corridor.yaml
description: "winding 800 mm corridor, four right-angle corners in 1100 mm junctions, into a small room"
start: {x_mm: 700, y_mm: 1000, theta_deg: 90}
goal: {x_mm: 8800, y_mm: 4900}
