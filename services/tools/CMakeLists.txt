# Command-line tools.
if(RDAR_WITH_SUMO)
  rdar_service(rdar_scenarios SOURCES rdar_scenarios.cc DEPS rdar_sim_sumo CLI11::CLI11)
endif()
# rdar_eval: closed-loop evaluation command over worker processes, resumable, with report.
if(RDAR_WITH_SUMO)
  rdar_service(rdar_eval SOURCES rdar_eval.cc DEPS rdar_eval_plan rdar_worker_pool CLI11::CLI11 rdar_sumo_malloc)
endif()
if(RDAR_WITH_SUMO AND TARGET eval_test)
  add_dependencies(eval_test rdar_eval)  # the resume test runs the command
endif()
# rdar_budget: the per-env-step time budget of a run from the monitor's JSON lines.
rdar_service(rdar_budget SOURCES rdar_budget.cc DEPS rdar_monitor_state CLI11::CLI11)
# rdar_log_check: SUMO-driven ego episodes against our event detector (off-road diagnosis).
if(RDAR_WITH_SUMO)
  rdar_service(rdar_log_check SOURCES rdar_log_check.cc DEPS rdar_eval_plan CLI11::CLI11)
endif()
# rdar_plot_csv: CSV columns to a PNG (deploy/rdar soak's resource figure).
rdar_service(rdar_plot_csv SOURCES rdar_plot_csv.cc DEPS rdar_plot CLI11::CLI11)
# rdar_distill: warm start of an RDAR scorer from a teacher ranking on recorded scenes (an extension).
rdar_service(rdar_distill SOURCES rdar_distill.cc DEPS rdar_rl_distill rdar_eval_core rdar_driving_tool_util CLI11::CLI11)
rdar_test(rdar_distill_tool_test SOURCES rdar_distill_tool_test.cc DEPS rdar_testing rdar_test_scenes rdar_driving rdar_model TIMEOUT 300)
if(TARGET rdar_distill_tool_test)
  add_dependencies(rdar_distill_tool_test rdar_distill)  # the test runs the command
endif()
