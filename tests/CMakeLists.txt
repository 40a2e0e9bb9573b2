# Test suite. Every folder below mirrors a folder of include/ or a part of the project and
# registers its own tests with sedloss_add_test(); tests of optional parts are added only when
# their dependency was found.
find_package(doctest CONFIG REQUIRED)

add_library(sedloss_doctest_main STATIC doctest_main.cpp)
target_link_libraries(sedloss_doctest_main PUBLIC doctest::doctest sedloss::sedloss)
target_include_directories(sedloss_doctest_main PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
sedloss_add_sanitizers(sedloss_doctest_main)

# sedloss_add_test(NAME source... [LIBS lib...] [LABELS label...])
function(sedloss_add_test name)
  cmake_parse_arguments(T "" "" "LIBS;LABELS" ${ARGN})
  add_executable(${name} ${T_UNPARSED_ARGUMENTS})
  target_link_libraries(${name} PRIVATE sedloss_doctest_main ${T_LIBS})
  sedloss_warnings(${name})
  sedloss_add_sanitizers(${name})
  add_test(NAME ${name} COMMAND ${name})
  if(T_LABELS)
    set_tests_properties(${name} PROPERTIES LABELS "${T_LABELS}")
  endif()
endfunction()

# Which parts to test (default: all); e.g. -DSEDLOSS_TEST_PARTS="losses;interop;package".
set(SEDLOSS_TEST_PARTS "losses;detail;metrics;io;interop;package;torch;tools;sednet"
    CACHE STRING "Test folders under tests/ to build")
foreach(part IN LISTS SEDLOSS_TEST_PARTS)
  add_subdirectory(${part})
endforeach()

# The Python package, when it is built (python/CMakeLists.txt, SEDLOSS_BUILD_PYTHON).
if(TARGET sedloss_python)
  add_subdirectory(python)
endif()
