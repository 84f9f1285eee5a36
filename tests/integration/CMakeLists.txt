# Multi-process tests and their helper processes.
if(RDAR_BUILD_TESTS)
  add_executable(rdar_dds_peer dds_peer.cc)
  target_link_libraries(rdar_dds_peer PRIVATE rdar_msgconv CLI11::CLI11)
  set_target_properties(rdar_dds_peer PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
endif()
foreach(t IN ITEMS param_server_process_test sim_worker_process_test e2e_test multihost_test deploy_test transport_kill_test)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${t}.cc)
    rdar_test(${t} SOURCES ${t}.cc DEPS rdar_testing rdar_msgconv TIMEOUT 300)
  endif()
endforeach()
if(TARGET sim_worker_process_test)
  # Whether the sim_worker is linked to tcmalloc (rdar_sumo_malloc, top CMakeLists.txt): its log must say so.
  target_compile_definitions(sim_worker_process_test PRIVATE RDAR_SUMO_ON_TCMALLOC=$<BOOL:${RDAR_SUMO_ON_TCMALLOC}>)
endif()
rdar_test(evaluator_hot_reload_test SOURCES evaluator_hot_reload_test.cc DEPS rdar_testing rdar_msgconv rdar_model TIMEOUT 300)
# learner.init_weights: the first submitted snapshot is the file's; bad files refused in one line; a checkpoint wins.
rdar_test(learner_process_test SOURCES learner_process_test.cc DEPS rdar_testing rdar_msgconv rdar_model TIMEOUT 300)
# Issue 19: Prometheus scraping the monitor's exporter (skips without /usr/bin/prometheus).
rdar_test(prometheus_test SOURCES prometheus_test.cc DEPS rdar_testing rdar_msgconv PkgConfig::CPPHTTPLIB TIMEOUT 300)
# deploy/rdar chaos (every role SIGKILLed and restarted, end checks) and soak (short).
rdar_test(chaos_test SOURCES chaos_test.cc DEPS rdar_testing rdar_msgconv TIMEOUT 600)
