# detail/: vexp accuracy (every instruction-set variant the CPU runs), and the fused kernels'
# bitwise independence of the thread count.
sedloss_add_test(sedloss_test_detail_vector_math test_vector_math.cpp LABELS detail)
sedloss_add_test(sedloss_test_detail_fused_determinism test_fused_determinism.cpp LABELS detail)
# The tabulated soft histograms (detail/tabulated_histogram.hpp) through the loss.
sedloss_add_test(sedloss_test_detail_tabulated_histogram test_tabulated_histogram.cpp
                 LABELS detail)

# The opt-in Eigen packet path of vexp, tested in its own binary (a program must not mix the
# two: SEDLOSS_HAS_EIGEN_SIMD changes the inline definition of vexp).
if(TARGET Eigen3::Eigen)
  sedloss_add_test(sedloss_test_detail_vector_math_eigen test_vector_math.cpp
                   LIBS Eigen3::Eigen LABELS detail)
  target_compile_definitions(sedloss_test_detail_vector_math_eigen PRIVATE SEDLOSS_HAS_EIGEN_SIMD)
endif()

# Thread-count independence and the tabulated path on every instruction set (see
# tests/losses/CMakeLists.txt).
foreach(level 0 1)
  foreach(name fused_determinism tabulated_histogram)
    add_test(NAME sedloss_test_detail_${name}_level${level} COMMAND sedloss_test_detail_${name})
    set_tests_properties(sedloss_test_detail_${name}_level${level} PROPERTIES
                         ENVIRONMENT SEDLOSS_VECTOR_LEVEL=${level} LABELS detail)
  endforeach()
endforeach()
