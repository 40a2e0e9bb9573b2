# One file per header of losses/ (and testing/gradient_check.hpp), in one binary.
sedloss_add_test(sedloss_test_losses_ops test_bins.cpp test_moments.cpp test_soft_histogram.cpp
                 test_kl_divergence.cpp test_nll.cpp test_inliers.cpp test_gradient_check.cpp
                 test_option_names.cpp test_ape.cpp test_soft_auc.cpp
                 LABELS core)
sedloss_add_test(sedloss_test_losses_sed_loss test_sed_loss.cpp LABELS core)
sedloss_add_test(sedloss_test_losses_edge_cases test_edge_cases.cpp LABELS core)
sedloss_add_test(sedloss_test_losses_parallel test_parallel.cpp LABELS core)
find_package(Threads REQUIRED)
target_link_libraries(sedloss_test_losses_parallel PRIVATE Threads::Threads)
sedloss_add_test(sedloss_test_losses_float32_centres test_float32_centres.cpp LABELS core)
if(TARGET sedloss::io)
  sedloss_add_test(sedloss_test_losses_soft_auc_prediction test_soft_auc_prediction.cpp
                   LIBS sedloss::io LABELS core)
  target_compile_definitions(sedloss_test_losses_soft_auc_prediction PRIVATE
                             SEDLOSS_PREDICTION_DIR="${PROJECT_SOURCE_DIR}/tests/data/prediction")
endif()

# The fused kernels on every instruction set (the CPU's widest is the default run above):
# SEDLOSS_VECTOR_LEVEL caps the run-time dispatch (1 = AVX2 + FMA, 0 = the build's baseline).
foreach(level 0 1)
  foreach(name sed_loss edge_cases)
    add_test(NAME sedloss_test_losses_${name}_level${level}
             COMMAND sedloss_test_losses_${name})
    set_tests_properties(sedloss_test_losses_${name}_level${level} PROPERTIES
                         ENVIRONMENT SEDLOSS_VECTOR_LEVEL=${level} LABELS core)
  endforeach()
endforeach()
