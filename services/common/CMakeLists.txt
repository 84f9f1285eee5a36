# Pieces shared by the RL services (learner, actor, evaluator).
rdar_library(rdar_services_common SOURCES rdar_config.cc DEPS rdar_service rdar_model)
rdar_library(rdar_driver_loader SOURCES driver_loader.cc DEPS rdar_service rdar_driving_factory)
