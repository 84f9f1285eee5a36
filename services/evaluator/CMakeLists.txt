rdar_library(rdar_evaluator_core SOURCES evaluator_core.cc DEPS rdar_eval_core rdar_model rdar_sim_core)
rdar_test(evaluator_core_test SOURCES evaluator_core_test.cc DEPS rdar_evaluator_core)
if(TARGET rdar_sim_sumo)
  rdar_service(evaluator SOURCES evaluator_service.cc
    DEPS rdar_evaluator_core rdar_sim_sumo rdar_services_common rdar_driver_loader rdar_msgconv rdar_sumo_malloc)
endif()
