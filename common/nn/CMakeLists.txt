# Neural-network core on Eigen: layers with explicit forward/backward, attention,
# flat parameters with an architecture hash, Adam, threading.
rdar_library(rdar_nn
  SOURCES params.cc layers.cc attention.cc adam.cc threading.cc
  DEPS rdar_core Eigen3::Eigen xxhash Threads::Threads)
rdar_test(nn_test SOURCES nn_test.cc DEPS rdar_nn TIMEOUT 120)
