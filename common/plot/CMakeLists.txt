# Line plots to PNG (cairo).
rdar_library(rdar_plot SOURCES plot.cc DEPS rdar_core PkgConfig::CAIRO)
rdar_test(plot_test SOURCES plot_test.cc DEPS rdar_plot)
