cmake_minimum_required(VERSION 3.16)
project(sedloss VERSION 0.1.0 LANGUAGES CXX
        DESCRIPTION "Distribution-matching uncertainty losses for stereo matching (SEDNet)")

set(SEDLOSS_TOP_LEVEL OFF)
if(CMAKE_CURRENT_SOURCE_DIR STREQUAL CMAKE_SOURCE_DIR)
  set(SEDLOSS_TOP_LEVEL ON)
endif()

option(SEDLOSS_BUILD_TESTS "Build the doctest suite" ${SEDLOSS_TOP_LEVEL})
option(SEDLOSS_BUILD_BENCH "Build the Google Benchmark suite (if found)" ${SEDLOSS_TOP_LEVEL})
option(SEDLOSS_BUILD_TOOLS "Build sedloss-eval (if its dependencies are found)" ${SEDLOSS_TOP_LEVEL})
option(SEDLOSS_BUILD_EXAMPLES "Build the SEDNet trainer example (needs LibTorch)" ${SEDLOSS_TOP_LEVEL})
option(SEDLOSS_BUILD_PYTHON "Build the Python package sedloss (if LibTorch, pybind11 and a Python with torch are found)" ${SEDLOSS_TOP_LEVEL})
option(SEDLOSS_BUILD_FUZZERS "Build libFuzzer targets for the file readers (needs clang)" OFF)
option(SEDLOSS_WITH_TORCH "Build the LibTorch adapter if LibTorch is found" ON)
option(SEDLOSS_WITH_OPENMP "Let the fused kernels use OpenMP threads if found" ON)
option(SEDLOSS_WITH_EIGEN_SIMD "vexp on Eigen's packet math instead of the built-in vector kernel (faster only with -march=native, see bench/README.md)" OFF)
set(SEDLOSS_SANITIZE "" CACHE STRING "Sanitizers for tests and tools, e.g. address,undefined")

if(SEDLOSS_TOP_LEVEL AND NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

# ---------------------------------------------------------------- core (header-only, std only)
add_library(sedloss INTERFACE)
add_library(sedloss::sedloss ALIAS sedloss)
target_include_directories(sedloss INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_compile_features(sedloss INTERFACE cxx_std_17)

set(SEDLOSS_HAS_OPENMP OFF)
if(SEDLOSS_WITH_OPENMP)
  find_package(OpenMP COMPONENTS CXX QUIET)
  if(OpenMP_CXX_FOUND)
    target_link_libraries(sedloss INTERFACE OpenMP::OpenMP_CXX)
    set(SEDLOSS_HAS_OPENMP ON)
  endif()
endif()

# ---------------------------------------------------------------- optional dependencies
find_package(Eigen3 3.3 CONFIG QUIET)
set(SEDLOSS_HAS_EIGEN_SIMD OFF)
if(SEDLOSS_WITH_EIGEN_SIMD AND TARGET Eigen3::Eigen)
  target_link_libraries(sedloss INTERFACE Eigen3::Eigen)
  target_compile_definitions(sedloss INTERFACE SEDLOSS_HAS_EIGEN_SIMD)
  set(SEDLOSS_HAS_EIGEN_SIMD ON)
endif()
find_package(xtensor CONFIG QUIET)
set(SEDLOSS_HAS_TORCH OFF)
if(SEDLOSS_WITH_TORCH)
  find_package(Torch CONFIG QUIET)
  if(Torch_FOUND)
    set(SEDLOSS_HAS_TORCH ON)
  endif()
endif()

message(STATUS "sedloss ${PROJECT_VERSION}: OpenMP=${SEDLOSS_HAS_OPENMP} Eigen=${Eigen3_FOUND} "
               "xtensor=${xtensor_FOUND} LibTorch=${SEDLOSS_HAS_TORCH}")

# Sanitizers apply to what this project builds itself (tests, tools, examples), never to consumers.
function(sedloss_add_sanitizers target)
  if(SEDLOSS_SANITIZE)
    target_compile_options(${target} PRIVATE -fsanitize=${SEDLOSS_SANITIZE} -fno-omit-frame-pointer
                                             -fno-sanitize-recover=all)
    target_link_options(${target} PRIVATE -fsanitize=${SEDLOSS_SANITIZE})
  endif()
endfunction()

function(sedloss_warnings target)
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
                                             -Wno-sign-conversion)
  endif()
endfunction()

# Compiled I/O part (PNG/PFM/NPY readers), used by the tools, examples and tests.
add_subdirectory(src/io)

# What the programs share: the progress bar (sedloss::cli) and the evaluation library
# (sedloss::evaluation) that sedloss-eval and the trainer both use.
if(SEDLOSS_BUILD_TOOLS OR SEDLOSS_BUILD_EXAMPLES)
  add_subdirectory(src/cli)
  add_subdirectory(src/evaluation)
endif()

# The LibTorch-free checkpoint reader of the trainer, also tested in builds without LibTorch.
if(SEDLOSS_BUILD_EXAMPLES OR SEDLOSS_BUILD_TESTS)
  include(${CMAKE_CURRENT_SOURCE_DIR}/examples/sednet/sednet_archive.cmake)
endif()

if(SEDLOSS_HAS_TORCH)
  add_subdirectory(adapters/torch)
endif()

if(SEDLOSS_BUILD_TOOLS)
  add_subdirectory(tools)
endif()

if(SEDLOSS_BUILD_EXAMPLES AND SEDLOSS_HAS_TORCH)
  add_subdirectory(examples/sednet)
endif()

if(SEDLOSS_BUILD_PYTHON AND SEDLOSS_HAS_TORCH)
  add_subdirectory(python)
endif()

if(SEDLOSS_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

if(SEDLOSS_BUILD_BENCH)
  add_subdirectory(bench)
endif()

if(SEDLOSS_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()

# ---------------------------------------------------------------- API reference (optional)
# `cmake --build <build> --target docs` writes <build>/docs/html/index.html from the headers'
# Doxygen comments; only when CMake finds Doxygen (Debian: doxygen) and sedloss is the top-level
# project.
if(SEDLOSS_TOP_LEVEL)
  find_package(Doxygen QUIET)
endif()
if(SEDLOSS_TOP_LEVEL AND DOXYGEN_FOUND)
  set(DOXYGEN_PROJECT_NAME "sedloss")
  set(DOXYGEN_PROJECT_BRIEF "${PROJECT_DESCRIPTION}")
  set(DOXYGEN_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/docs)
  set(DOXYGEN_USE_MDFILE_AS_MAINPAGE ${CMAKE_CURRENT_SOURCE_DIR}/README.md)
  set(DOXYGEN_STRIP_FROM_INC_PATH include adapters/torch/include)
  set(DOXYGEN_STRIP_FROM_PATH ${CMAKE_CURRENT_SOURCE_DIR})
  set(DOXYGEN_EXCLUDE_SYMBOLS "detail" "sedloss::detail" "sedloss::torch::detail")
  set(DOXYGEN_EXTENSION_MAPPING "hpp=C++")
  set(DOXYGEN_FILE_PATTERNS "*.hpp" "*.md")
  set(DOXYGEN_WARN_IF_UNDOCUMENTED NO)
  set(DOXYGEN_WARN_IF_INCOMPLETE_DOC NO)
  set(DOXYGEN_QUIET YES)
  doxygen_add_docs(docs ${CMAKE_CURRENT_SOURCE_DIR}/README.md docs/design.md docs/limits.md
                   include/sedloss adapters/torch/include adapters/torch/README.md
                   WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
                   COMMENT "API reference: ${CMAKE_CURRENT_BINARY_DIR}/docs/html/index.html")
endif()

# ---------------------------------------------------------------- install + package config
install(DIRECTORY include/sedloss DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS sedloss EXPORT sedlossTargets)
install(EXPORT sedlossTargets NAMESPACE sedloss:: FILE sedlossTargets.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/sedloss)
configure_package_config_file(cmake/sedlossConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/sedlossConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/sedloss)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/sedlossConfigVersion.cmake
  COMPATIBILITY SameMajorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/sedlossConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/sedlossConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/sedloss)
