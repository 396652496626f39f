dynamics: "integrator1_2d"
# use default parameters
