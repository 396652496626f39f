environment:
  min: [0, 0]
  max: [5, 5]
  obstacles: []
    # - type: box
    #   center: [3.1, 1.1]
    #   size: [0.5, 0.25]
    # - type: box
    #   center: [1.5, 1.3]
    #   size: [0.5, 0.25]
robots:
  - type: integrator2_2d_v0
    start: [1,2.5,0,0]
    goal: [4,2.5,0,0]
  - type: integrator2_2d_v0
    start: [4,2.5,0,0]
    goal: [1,2.5,0,0]
  - type: integrator2_2d_v0
    start: [2.5,1,0,0]
    goal: [2.5,4,0,0]
