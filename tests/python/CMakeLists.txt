# The Python package (python/): pytest over the module built into <build>/python, and the pip
# route (python/setup.py) in a temporary virtual environment (label "slow": it compiles the
# sources again). Needs pytest for the package's interpreter (Debian: python3-pytest).
set(py ${SEDLOSS_PYTHON_EXECUTABLE})
execute_process(COMMAND ${py} -c "import pytest" RESULT_VARIABLE pytest_missing
                OUTPUT_QUIET ERROR_QUIET)
if(pytest_missing)
  message(STATUS "Python tests: ${py} has no pytest (Debian: python3-pytest); not added")
  return()
endif()

set(env "PYTHONPATH=${SEDLOSS_PYTHON_DIR}:${CMAKE_CURRENT_SOURCE_DIR}" "PYTHONDONTWRITEBYTECODE=1"
        "OMP_NUM_THREADS=1")
if(TARGET sedloss-eval)
  list(APPEND env "SEDLOSS_EVAL_EXE=$<TARGET_FILE:sedloss-eval>")
endif()
foreach(part loss metrics distributed errors readme)
  add_test(NAME sedloss_python_${part}
           COMMAND ${py} -m pytest -q -p no:cacheprovider --rootdir ${CMAKE_CURRENT_SOURCE_DIR}
                   ${CMAKE_CURRENT_SOURCE_DIR}/test_${part}.py)
  set_tests_properties(sedloss_python_${part} PROPERTIES ENVIRONMENT "${env}" LABELS python)
endforeach()

add_test(NAME sedloss_python_pip_install
         COMMAND ${py} ${CMAKE_CURRENT_SOURCE_DIR}/pip_install.py ${PROJECT_SOURCE_DIR})
set_tests_properties(sedloss_python_pip_install PROPERTIES
  ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1" LABELS "python;slow" SKIP_RETURN_CODE 77
  TIMEOUT 2400 RUN_SERIAL ON)
