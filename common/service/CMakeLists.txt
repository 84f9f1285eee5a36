# Service skeleton (main shape, signals, config loading) and the stats reporter.
rdar_library(rdar_service SOURCES service.cc reporter.cc DEPS rdar_transport rdar_scene CLI11::CLI11)
