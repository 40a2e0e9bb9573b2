# Interop tests build only when their dependency was found by the top-level CMakeLists.
if(Eigen3_FOUND)
  sedloss_add_test(sedloss_test_interop_eigen test_eigen.cpp LIBS Eigen3::Eigen LABELS interop)
endif()
if(xtensor_FOUND)
  sedloss_add_test(sedloss_test_interop_xtensor test_xtensor.cpp LIBS xtensor LABELS interop)
endif()
