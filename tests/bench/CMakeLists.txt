# Benchmarks: not part of ctest; run them all with deploy/bench.sh (each prints a table).
rdar_bench(transport_bench SOURCES transport_bench.cc DEPS rdar_testing rdar_msgconv)
target_compile_definitions(transport_bench PRIVATE RDAR_BINARY_DIR="${PROJECT_BINARY_DIR}")
rdar_bench(nn_bench SOURCES nn_bench.cc DEPS rdar_nn)
rdar_bench(rdar_bench SOURCES rdar_bench.cc DEPS rdar_learner)
if(RDAR_WITH_SUMO)
  rdar_bench(sim_bench SOURCES sim_bench.cc DEPS rdar_sim_sumo rdar_testing rdar_msgconv CLI11::CLI11 rdar_sumo_malloc)
  # RSS and heap over many resets (the soak's per-episode growth).
  rdar_bench(sim_memory_bench SOURCES sim_memory_bench.cc DEPS rdar_sim_sumo rdar_testing CLI11::CLI11)
  # The TraCI peer is its own process (libtracicpp beside libsumocpp in one binary is not supported).
  rdar_bench(sim_bench_traci SOURCES sim_bench_traci.cc DEPS SUMO::libtracicpp CLI11::CLI11 rdar_core)
  if(TARGET sim_worker)
    add_dependencies(sim_bench sim_worker sim_bench_traci)
  endif()
endif()
rdar_bench(driving_bench SOURCES driving_bench.cc DEPS rdar_driving)
if(TARGET rdar_sim_sumo)
  # The deployed system against bare SUMO.
  rdar_bench(system_bench SOURCES system_bench.cc DEPS rdar_testing rdar_sim_sumo rdar_monitor_state CLI11::CLI11 rdar_sumo_malloc)
  target_compile_definitions(system_bench PRIVATE RDAR_BINARY_DIR="${PROJECT_BINARY_DIR}")
endif()
# Issue 19: snapshot fan-out, discovery and heartbeat traffic against the number of readers, and one
# learner's trajectories/s (docs/scale_plan.md). Needs root (own network namespace).
rdar_bench(scale_bench SOURCES scale_bench.cc DEPS rdar_testing rdar_msgconv rdar_learner)
target_compile_definitions(scale_bench PRIVATE RDAR_BINARY_DIR="${PROJECT_BINARY_DIR}")
if(TARGET rdar_dds_peer)
  add_dependencies(scale_bench rdar_dds_peer)
endif()
