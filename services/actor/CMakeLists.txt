rdar_library(rdar_actor_core SOURCES env_endpoint.cc actor_core.cc DEPS rdar_model rdar_driving_api rdar_sim_core)
rdar_test(actor_core_test SOURCES actor_core_test.cc DEPS rdar_actor_core rdar_eval_core rdar_driving)
rdar_library(rdar_actor_dds SOURCES dds_endpoint.cc DEPS rdar_actor_core rdar_msgconv)
rdar_test(dds_endpoint_test SOURCES dds_endpoint_test.cc DEPS rdar_actor_dds rdar_testing TIMEOUT 120)
rdar_service(actor SOURCES actor_service.cc
  DEPS rdar_actor_dds rdar_actor_core rdar_services_common rdar_driver_loader rdar_unroll_msg rdar_msgconv)
