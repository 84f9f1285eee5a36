# DDS adapter layer: the only library of common/ that links Fast DDS.
rdar_library(rdar_transport SOURCES experiment.cc dds.cc DEPS rdar_core rdar_idl fastrtps fastcdr)
target_compile_definitions(rdar_transport PUBLIC
  RDAR_DEFAULT_QOS_FILE="${PROJECT_SOURCE_DIR}/configs/qos/rdar_qos.xml")
rdar_library(rdar_msgconv SOURCES msg_convert.cc DEPS rdar_transport rdar_scene)
rdar_test(transport_test SOURCES transport_test.cc DEPS rdar_msgconv rdar_testing TIMEOUT 120)
rdar_library(rdar_unroll_msg SOURCES unroll_convert.cc DEPS rdar_msgconv rdar_rl)
rdar_test(unroll_convert_test SOURCES unroll_convert_test.cc DEPS rdar_unroll_msg)
