dynamics: "integrator2_3d"
# use default parameters
