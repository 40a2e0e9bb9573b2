# Packaging checks: install + find_package consumer, add_subdirectory consumer, ODR, C++20,
# and every public core header compiling on its own.

# ODR: all core headers in two translation units of one program.
sedloss_add_test(sedloss_test_package_odr odr_a.cpp odr_b.cpp LABELS package)

# C++20 compile check of the core headers.
sedloss_add_test(sedloss_test_package_cxx20 cxx20.cpp LABELS package)
set_target_properties(sedloss_test_package_cxx20 PROPERTIES CXX_STANDARD 20 CXX_STANDARD_REQUIRED ON)

# Each public core header is self-contained (one generated translation unit per header).
file(GLOB_RECURSE core_headers RELATIVE ${PROJECT_SOURCE_DIR}/include
     ${PROJECT_SOURCE_DIR}/include/sedloss/losses/*.hpp
     ${PROJECT_SOURCE_DIR}/include/sedloss/testing/*.hpp)
list(APPEND core_headers sedloss/sedloss.hpp sedloss/fwd.hpp sedloss/error.hpp sedloss/view.hpp
     sedloss/detail/blocks.hpp sedloss/detail/fused_kernels.hpp)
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
