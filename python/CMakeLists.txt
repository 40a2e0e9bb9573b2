# The Python package `sedloss` (python/sedloss/) with its extension module sedloss._C, built into
# <build>/python/sedloss/ so that PYTHONPATH=<build>/python imports it. Needs the LibTorch adapter
# (sedloss::torch), the evaluation library (sedloss::evaluation), pybind11 (Debian: pybind11-dev)
# and a Python 3 interpreter that imports torch (Debian: python3-torch, whose libtorch is the
# libtorch-dev the adapter links). The interpreter is Python3_EXECUTABLE, by default Debian's
# /usr/bin/python3 where python3-torch installs. `pip install ./python --no-build-isolation`
# (python/setup.py) builds the same sources without CMake.
if(NOT SEDLOSS_HAS_TORCH OR NOT TARGET sedloss::evaluation)
  message(STATUS "sedloss Python module: needs LibTorch and sedloss::evaluation; not built")
  return()
endif()

if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3)
endif()
find_package(Python3 COMPONENTS Interpreter Development.Module QUIET)
find_package(pybind11 CONFIG QUIET)
if(NOT Python3_FOUND OR NOT pybind11_FOUND)
  message(STATUS "sedloss Python module: needs Python 3 (interpreter and headers) and pybind11; "
                 "not built")
  return()
endif()

# What torch's own extensions are built with (torch.utils.cpp_extension does the same): the
# pybind11 ABI tags, so that the module shares torch's pybind11 internals, and the directory of
# libtorch_python, the library behind the tensor type casters.
execute_process(
  COMMAND "${Python3_EXECUTABLE}" -c
          "import os, torch; c = torch._C; print(';'.join([os.path.join(os.path.dirname(torch.__file__), 'lib'), torch.__version__.split('+')[0], c._PYBIND11_COMPILER_TYPE, c._PYBIND11_STDLIB, c._PYBIND11_BUILD_ABI]))"
  RESULT_VARIABLE torch_python_result
  OUTPUT_VARIABLE torch_python_info
  ERROR_QUIET OUTPUT_STRIP_TRAILING_WHITESPACE)
if(NOT torch_python_result EQUAL 0)
  message(STATUS "sedloss Python module: ${Python3_EXECUTABLE} cannot import torch "
                 "(Debian: python3-torch); not built")
  return()
endif()
list(GET torch_python_info 0 torch_python_lib_dir)
list(GET torch_python_info 1 torch_python_version)
list(GET torch_python_info 2 torch_pybind11_compiler)
list(GET torch_python_info 3 torch_pybind11_stdlib)
list(GET torch_python_info 4 torch_pybind11_abi)
if(Torch_VERSION AND NOT torch_python_version MATCHES "^${Torch_VERSION}")
  message(STATUS "sedloss Python module: the interpreter's torch ${torch_python_version} is not "
                 "the LibTorch ${Torch_VERSION} the adapter links; not built")
  return()
endif()
find_library(SEDLOSS_TORCH_PYTHON_LIBRARY torch_python
             HINTS "${torch_python_lib_dir}" "${TORCH_INSTALL_PREFIX}/lib")
if(NOT SEDLOSS_TORCH_PYTHON_LIBRARY)
  message(STATUS "sedloss Python module: libtorch_python not found; not built")
  return()
endif()

set(SEDLOSS_PYTHON_DIR ${CMAKE_CURRENT_BINARY_DIR} CACHE INTERNAL "PYTHONPATH of the built package")
set(SEDLOSS_PYTHON_EXECUTABLE ${Python3_EXECUTABLE} CACHE INTERNAL "the interpreter it is built for")
set(package_dir ${CMAKE_CURRENT_BINARY_DIR}/sedloss)

# The extension is a shared object: the static libraries it takes in are compiled as PIC.
set_target_properties(sedloss_evaluation PROPERTIES POSITION_INDEPENDENT_CODE ON)

add_library(sedloss_python MODULE
  src/torch_bindings.cpp    # the loss on tensors (the one torch translation unit)
  src/metrics_bindings.cpp) # the metrics on numpy arrays (pybind11 only)
target_link_libraries(sedloss_python PRIVATE sedloss::torch sedloss::evaluation
                      pybind11::headers Python3::Module ${SEDLOSS_TORCH_PYTHON_LIBRARY})
target_compile_definitions(sedloss_python PRIVATE
  TORCH_EXTENSION_NAME=_C TORCH_API_INCLUDE_EXTENSION_H
  SEDLOSS_VERSION="${PROJECT_VERSION}"
  PYBIND11_COMPILER_TYPE="${torch_pybind11_compiler}"
  PYBIND11_STDLIB="${torch_pybind11_stdlib}"
  PYBIND11_BUILD_ABI="${torch_pybind11_abi}")
set_target_properties(sedloss_python PROPERTIES
  OUTPUT_NAME _C PREFIX "" SUFFIX ".${Python3_SOABI}${CMAKE_SHARED_MODULE_SUFFIX}"
  LIBRARY_OUTPUT_DIRECTORY ${package_dir}
  CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
if(SEDLOSS_HAS_OPENMP)
  target_link_libraries(sedloss_python PRIVATE OpenMP::OpenMP_CXX)
endif()
sedloss_warnings(sedloss_python)

# The pure-Python part, copied next to the module (configure_file: edits re-run CMake).
set(SEDLOSS_PYTHON_SOURCES
  __init__.py _checks.py loss.py functional.py reference.py metrics.py)
foreach(file IN LISTS SEDLOSS_PYTHON_SOURCES)
  configure_file(sedloss/${file} ${package_dir}/${file} COPYONLY)
endforeach()

message(STATUS "sedloss Python module: ${package_dir} (${Python3_EXECUTABLE}, torch "
               "${torch_python_version})")
