# One file per header of metrics/, in one binary.
sedloss_add_test(sedloss_test_metrics test_disparity_errors.cpp test_density_curve.cpp
                 test_sparsification.cpp test_uncertainty_errors.cpp test_report.cpp
                 test_distribution_match.cpp test_accumulator.cpp test_density_buckets.cpp
                 test_calibration.cpp test_ranking.cpp
                 LABELS metrics)

# The accumulator's first pass on every instruction set (SEDLOSS_VECTOR_LEVEL caps the library's
# run-time dispatch, see tests/losses/CMakeLists.txt).
foreach(level 0 1)
  add_test(NAME sedloss_test_metrics_accumulator_level${level}
           COMMAND sedloss_test_metrics --source-file=*test_accumulator*)
  set_tests_properties(sedloss_test_metrics_accumulator_level${level} PROPERTIES
                       ENVIRONMENT SEDLOSS_VECTOR_LEVEL=${level} LABELS metrics)
endforeach()
