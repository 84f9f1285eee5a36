# sim_worker: the protocol core (ownership, scenario sets, one answer per command; no DDS entities)
# with its unit test, and the thin DDS service. Needs SUMO (scenario sets, the sumo backend).
if(RDAR_WITH_SUMO)
  rdar_library(rdar_sim_worker_core SOURCES worker_core.cc DEPS rdar_sim_sumo rdar_msgconv)
  rdar_test(sim_worker_core_test SOURCES worker_core_test.cc DEPS rdar_sim_worker_core)
  rdar_service(sim_worker SOURCES sim_worker.cc DEPS rdar_sim_worker_core rdar_service rdar_sumo_malloc)
endif()
