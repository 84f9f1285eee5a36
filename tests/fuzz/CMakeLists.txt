# libFuzzer harnesses (RDAR_FUZZ=ON with clang; deploy/fuzz.sh builds and runs them). Each links
# only the libraries of the decoder it drives; `rdar_fuzzers` builds them all and the seed tool.
set(RDAR_FUZZERS fuzz_trajectory fuzz_snapshot fuzz_weight_files fuzz_learner_checkpoint fuzz_driving_model
    fuzz_episodes fuzz_config fuzz_scenario_sets fuzz_driving_data)
set(RDAR_FUZZERS ${RDAR_FUZZERS} PARENT_SCOPE)

# The scenario-set reader lives with the SUMO simulator; it does not need libsumo itself.
add_library(rdar_fuzz_scenario_sets STATIC ${PROJECT_SOURCE_DIR}/common/sim/scenario_gen.cc)
target_include_directories(rdar_fuzz_scenario_sets PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(rdar_fuzz_scenario_sets PUBLIC rdar_core yaml-cpp Eigen3::Eigen)  # Eigen: fuzz_common.h

set(deps_fuzz_trajectory rdar_learner rdar_unroll_msg)
set(deps_fuzz_snapshot rdar_model rdar_msgconv rdar_param_store)
set(deps_fuzz_weight_files rdar_eval_core)
set(deps_fuzz_learner_checkpoint rdar_learner)
set(deps_fuzz_driving_model rdar_driving)
set(deps_fuzz_episodes rdar_eval_core)
set(deps_fuzz_config rdar_services_common rdar_param_store rdar_sim_core rdar_driving_factory)
set(deps_fuzz_scenario_sets rdar_fuzz_scenario_sets)
set(deps_fuzz_driving_data rdar_driving)

add_custom_target(rdar_fuzzers)
foreach(f ${RDAR_FUZZERS})
  add_executable(${f} ${f}.cc)
  target_link_libraries(${f} PRIVATE ${deps_${f}} Threads::Threads)
  target_include_directories(${f} PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_options(${f} PRIVATE -fsanitize=fuzzer)
  set_target_properties(${f} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/fuzz)
  add_dependencies(rdar_fuzzers ${f})
endforeach()

add_executable(make_seeds make_seeds.cc)
target_link_libraries(make_seeds PRIVATE rdar_learner rdar_unroll_msg rdar_eval_core rdar_driving rdar_fuzz_scenario_sets
                      Threads::Threads)
target_include_directories(make_seeds PRIVATE ${PROJECT_SOURCE_DIR})
set_target_properties(make_seeds PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/fuzz)
add_dependencies(rdar_fuzzers make_seeds)
