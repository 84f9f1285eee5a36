rdar_library(rdar_param_store SOURCES param_store.cc DEPS rdar_core)
rdar_test(param_store_test SOURCES param_store_test.cc DEPS rdar_param_store)
rdar_service(param_server SOURCES param_server.cc DEPS rdar_param_store rdar_service rdar_msgconv)
