rdar_library(rdar_monitor_state SOURCES monitor_state.cc prometheus_text.cc budget_table.cc DEPS rdar_core rdar_plot)
rdar_test(monitor_state_test SOURCES monitor_state_test.cc DEPS rdar_monitor_state)
# The Prometheus endpoint (cpp-httplib from Debian: libcpp-httplib-dev).
rdar_library(rdar_metrics_http SOURCES metrics_http.cc DEPS rdar_core PkgConfig::CPPHTTPLIB)
rdar_service(monitor SOURCES monitor.cc DEPS rdar_monitor_state rdar_metrics_http rdar_service)
