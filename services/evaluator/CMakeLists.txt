if(TARGET rdar_sim_sumo)
  rdar_service(evaluator SOURCES evaluator_service.cc
    DEPS rdar_eval_core rdar_sim_sumo rdar_services_common rdar_driver_loader rdar_msgconv)
endif()
