environment:
  min: [0, 0, 0]
  max: [5, 5, 5]
  obstacles: []
robots:
  - type: integrator2_3d_v0
    start: [1,2.5,3,0,0,0]
    goal: [4,2.5,3,0,0,0]
