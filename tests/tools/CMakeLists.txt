# The programs' progress bar, and sedloss-eval against the Python reference of its metrics.
if(TARGET sedloss::cli)
  sedloss_add_test(sedloss_test_progress_bar test_progress_bar.cpp LIBS sedloss::cli LABELS tools)
endif()
find_package(nlohmann_json 3 CONFIG QUIET)
if(TARGET sedloss-eval AND TARGET nlohmann_json::nlohmann_json)
  sedloss_add_test(sedloss_test_sedloss_eval test_sedloss_eval.cpp
                   LIBS sedloss::evaluation sedloss::io nlohmann_json::nlohmann_json LABELS tools)
  target_compile_definitions(sedloss_test_sedloss_eval PRIVATE
                             SEDLOSS_EVAL_EXE="$<TARGET_FILE:sedloss-eval>"
                             SEDLOSS_REFERENCE_EVAL="${CMAKE_CURRENT_SOURCE_DIR}/reference_eval.py"
                             SEDLOSS_REFERENCE_REPORT="${CMAKE_CURRENT_SOURCE_DIR}/reference_report.py"
                             SEDLOSS_REFERENCE_QUANTILES="${CMAKE_CURRENT_SOURCE_DIR}/reference_quantiles.py")
  add_dependencies(sedloss_test_sedloss_eval sedloss-eval)
endif()
