environment:
  min: [0, 0]
  max: [5, 5]
  obstacles: []
robots:
  - type: integrator2_2d_v0
    start: [1,2.5,0,0]
    goal: [4,2.5,0,0]
