# The driving policy π^D: the seam (driving_policy.h) and its implementations.
rdar_library(rdar_driving_api SOURCES driving_policy.cc DEPS rdar_scene)
rdar_test(driving_policy_test SOURCES driving_policy_test.cc DEPS rdar_driving_api)
