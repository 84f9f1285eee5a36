rdar_library(rdar_monitor_state SOURCES monitor_state.cc DEPS rdar_core rdar_plot)
rdar_test(monitor_state_test SOURCES monitor_state_test.cc DEPS rdar_monitor_state)
rdar_service(monitor SOURCES monitor.cc DEPS rdar_monitor_state rdar_service)
