# a dead-end alcove 1000 mm wide and 1500 mm deep off an 800 mm corridor: the robot, inside and facing the dead end, must turn round there and crawl back to the room
name: alcove
map: alcove.yaml
description: "a dead-end alcove 1000 mm wide and 1500 mm deep off an 800 mm corridor: the robot, inside and facing the dead end, must turn round there and crawl back to the room"
start: {x_mm: 5400, y_mm: 1500, theta_deg: 0}
goal: {x_mm: 1200, y_mm: 1500}
