# Benchmarks: not part of ctest; run them all with deploy/bench.sh (each prints a table).
rdar_bench(transport_bench SOURCES transport_bench.cc DEPS rdar_testing rdar_msgconv)
target_compile_definitions(transport_bench PRIVATE RDAR_BINARY_DIR="${PROJECT_BINARY_DIR}")
rdar_bench(nn_bench SOURCES nn_bench.cc DEPS rdar_nn)
rdar_bench(rdar_bench SOURCES rdar_bench.cc DEPS rdar_learner)
if(RDAR_WITH_SUMO)
  rdar_bench(sim_bench SOURCES sim_bench.cc DEPS rdar_sim_sumo)
endif()
rdar_bench(driving_bench SOURCES driving_bench.cc DEPS rdar_driving)
