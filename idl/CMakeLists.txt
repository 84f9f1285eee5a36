# The topic types, generated at build time by fastddsgen into the build tree (never committed)
# and exposed as one library target: rdar_idl.
find_program(FASTDDSGEN fastddsgen REQUIRED)
set(IDL_OUT ${PROJECT_BINARY_DIR}/generated/idl)
set(IDL_SRCS ${IDL_OUT}/rdar.cxx ${IDL_OUT}/rdarPubSubTypes.cxx)
add_custom_command(
  OUTPUT ${IDL_SRCS} ${IDL_OUT}/rdar.h ${IDL_OUT}/rdarPubSubTypes.h
  COMMAND ${CMAKE_COMMAND} -E make_directory ${IDL_OUT}
  COMMAND ${FASTDDSGEN} -replace -d ${IDL_OUT} ${CMAKE_CURRENT_SOURCE_DIR}/rdar.idl
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/rdar.idl
  COMMENT "fastddsgen rdar.idl"
  VERBATIM)
add_library(rdar_idl STATIC ${IDL_SRCS})
target_include_directories(rdar_idl PUBLIC ${PROJECT_BINARY_DIR}/generated)
target_link_libraries(rdar_idl PUBLIC fastrtps fastcdr)
target_compile_options(rdar_idl PRIVATE -w)
