# The demo course: real stairs (0.15 m riser x 0.20 m tread) up to a 2 m landing,
# then a flight down with 0.28 m treads, and a wide 0.25 m-tread flight to the side.
name: demo
features:
  - type: stairs
    origin: [1.0, 0.0]
    yaw: 0.0
    width: 1.6
    treads: [0.20, 0.20, 0.20, 0.20, 2.0]
    risers: [0.15, 0.15, 0.15, 0.15, 0.15]
  - type: stairs
    origin: [3.8, 0.0]
    yaw: 0.0
    width: 1.6
    treads: [0.28, 0.28, 0.28, 0.28, 0.28]
    risers: [-0.15, -0.15, -0.15, -0.15, -0.15]
  - type: stairs
    origin: [2.8, -0.8]
    yaw: -1.5707963
    width: 1.2
    treads: [0.25, 0.25, 0.25, 0.25, 0.8]
    risers: [-0.15, -0.15, -0.15, -0.15, -0.15]
