# Packaging checks: install + find_package consumer, add_subdirectory consumer, ODR, C++20,
# and every public core header compiling on its own.

# ODR: all core headers in two translation units of one program.
sedloss_add_test(sedloss_test_package_odr odr_a.cpp odr_b.cpp LABELS package)

# C++20 compile check of the core headers.
sedloss_add_test(sedloss_test_package_cxx20 cxx20.cpp LABELS package)
set_target_properties(sedloss_test_package_cxx20 PROPERTIES CXX_STANDARD 20 CXX_STANDARD_REQUIRED ON)

# Each public core header is self-contained (one generated translation unit per header). A new
# header of the core is added to this list.
set(core_headers
    sedloss/sedloss.hpp sedloss/fwd.hpp sedloss/error.hpp sedloss/view.hpp
    sedloss/losses/bins.hpp sedloss/losses/inliers.hpp sedloss/losses/kl_divergence.hpp
    sedloss/losses/moments.hpp sedloss/losses/nll.hpp sedloss/losses/reducer.hpp
    sedloss/losses/sed_loss.hpp sedloss/losses/soft_histogram.hpp sedloss/losses/ape.hpp
    sedloss/losses/soft_auc.hpp sedloss/losses/option_names.hpp
    sedloss/metrics/accumulator.hpp sedloss/metrics/common.hpp sedloss/metrics/density_curve.hpp
    sedloss/metrics/disparity_errors.hpp sedloss/metrics/distribution_match.hpp
    sedloss/metrics/metrics.hpp sedloss/metrics/ranking.hpp sedloss/metrics/report.hpp
    sedloss/metrics/sparsification.hpp sedloss/metrics/uncertainty_errors.hpp
    sedloss/testing/gradient_check.hpp
    sedloss/detail/blocks.hpp sedloss/detail/config.hpp sedloss/detail/dispatch.hpp
    sedloss/detail/fused_kernels.hpp sedloss/detail/tabulated_histogram.hpp
    sedloss/detail/vector_math.hpp
    sedloss/detail/sed_loss/pixels.hpp sedloss/detail/sed_loss/tile_kernels.hpp
    sedloss/detail/sed_loss/moments_pass.hpp sedloss/detail/sed_loss/tiles.hpp
    sedloss/detail/key_selection.hpp)
set(header_sources)
foreach(header IN LISTS core_headers)
  string(MAKE_C_IDENTIFIER ${header} stem)
  set(source ${CMAKE_CURRENT_BINARY_DIR}/self_contained/${stem}.cpp)
  file(CONFIGURE OUTPUT ${source} CONTENT "#include \"${header}\"\n#include \"${header}\"\n")
  list(APPEND header_sources ${source})
endforeach()
add_library(sedloss_header_check OBJECT ${header_sources})
target_link_libraries(sedloss_header_check PRIVATE sedloss::sedloss)
sedloss_warnings(sedloss_header_check)

# The core headers with Clang too (their vector code uses GCC and Clang extensions alike).
find_program(SEDLOSS_CLANGXX clang++)
if(SEDLOSS_CLANGXX)
  add_test(NAME sedloss_test_package_clang
           COMMAND ${SEDLOSS_CLANGXX} -std=c++20 -fsyntax-only -Wall -Wextra -Werror
                   -I${PROJECT_SOURCE_DIR}/include ${CMAKE_CURRENT_SOURCE_DIR}/cxx20.cpp)
  set_tests_properties(sedloss_test_package_clang PROPERTIES LABELS package)
endif()

# Consumers. The install fixture builds a core-only copy (no torch, tools, tests) in the build tree.
set(package_dir ${CMAKE_CURRENT_BINARY_DIR})
add_test(NAME sedloss_package_install
         COMMAND ${CMAKE_COMMAND} -DSOURCE=${PROJECT_SOURCE_DIR} -DBUILD=${package_dir}/core-build
                 -DPREFIX=${package_dir}/install "-DGENERATOR=${CMAKE_GENERATOR}"
                 -DCXX=${CMAKE_CXX_COMPILER} -DLAUNCHER=${CMAKE_CXX_COMPILER_LAUNCHER}
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/install_core.cmake)
set_tests_properties(sedloss_package_install PROPERTIES FIXTURES_SETUP sedloss_installed
                     LABELS package)

add_test(NAME sedloss_package_find_package
         COMMAND ${CMAKE_CTEST_COMMAND} --build-and-test ${PROJECT_SOURCE_DIR}/examples/minimal
                 ${package_dir}/find-package --build-generator ${CMAKE_GENERATOR}
                 --build-options -DCMAKE_PREFIX_PATH=${package_dir}/install
                 -DCMAKE_CXX_COMPILER=${CMAKE_CXX_COMPILER} -DCMAKE_BUILD_TYPE=Release
                 --test-command sedloss_minimal)
set_tests_properties(sedloss_package_find_package PROPERTIES FIXTURES_REQUIRED sedloss_installed
                     LABELS package)

add_test(NAME sedloss_package_add_subdirectory
         COMMAND ${CMAKE_CTEST_COMMAND} --build-and-test ${CMAKE_CURRENT_SOURCE_DIR}/add_subdirectory
                 ${package_dir}/add-subdirectory --build-generator ${CMAKE_GENERATOR}
                 --build-target sedloss_minimal
                 --build-options -DSEDLOSS_SOURCE_DIR=${PROJECT_SOURCE_DIR}
                 -DCMAKE_CXX_COMPILER=${CMAKE_CXX_COMPILER} -DCMAKE_BUILD_TYPE=Release
                 --test-command minimal/sedloss_minimal)
set_tests_properties(sedloss_package_add_subdirectory PROPERTIES LABELS package)

# The LibTorch adapter's package is relocatable: install, copy elsewhere, consume the copy.
if(SEDLOSS_HAS_TORCH)
  add_test(NAME sedloss_package_torch_relocatable
           COMMAND ${CMAKE_COMMAND} -DSOURCE=${PROJECT_SOURCE_DIR} -DWORK=${package_dir}/relocate
                   "-DGENERATOR=${CMAKE_GENERATOR}" -DCXX=${CMAKE_CXX_COMPILER}
                   -DLAUNCHER=${CMAKE_CXX_COMPILER_LAUNCHER} -DTORCH_DIR=${Torch_DIR}
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/relocate_torch.cmake)
  set_tests_properties(sedloss_package_torch_relocatable PROPERTIES LABELS package TIMEOUT 1800)
endif()
