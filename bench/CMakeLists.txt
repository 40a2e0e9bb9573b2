# Google Benchmark suite (not part of the test run; CI only builds it). See bench/README.md.
find_package(benchmark CONFIG QUIET)
if(NOT benchmark_FOUND)
  message(STATUS "sedloss: Google Benchmark not found, bench/ skipped")
  return()
endif()

# Build configuration printed in the benchmark context.
string(TOUPPER "${CMAKE_BUILD_TYPE}" build_type_upper)
set(SEDLOSS_BENCH_BUILD_TYPE "${CMAKE_BUILD_TYPE}")
set(SEDLOSS_BENCH_FLAGS "${CMAKE_CXX_FLAGS} ${CMAKE_CXX_FLAGS_${build_type_upper}}")
string(STRIP "${SEDLOSS_BENCH_FLAGS}" SEDLOSS_BENCH_FLAGS)
configure_file(bench_config.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/bench_config.hpp @ONLY)

# The LibTorch baseline, in one translation unit shared by both executables.
if(SEDLOSS_HAS_TORCH)
  add_library(sedloss_bench_torch_reference STATIC torch_reference.cpp)
  target_link_libraries(sedloss_bench_torch_reference PUBLIC ${TORCH_LIBRARIES} sedloss::torch)
  target_compile_features(sedloss_bench_torch_reference PUBLIC cxx_std_17)
  target_compile_definitions(sedloss_bench_torch_reference PUBLIC SEDLOSS_BENCH_HAS_TORCH)
endif()

add_executable(sedloss_bench bench_main.cpp bench_loss.cpp bench_ops.cpp bench_metrics.cpp)
target_include_directories(sedloss_bench PRIVATE ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(sedloss_bench PRIVATE sedloss::sedloss benchmark::benchmark)

# Heap of one loss call: the fused loss alone (no LibTorch in the process, so that its RSS
# measured from outside is the loss's), and the LibTorch baseline in its own binary. The
# counting malloc is shared with tests/torch/test_memory.cpp: tests/support/ is a plain source
# folder (no target), so it is there whether or not the tests are built.
add_executable(sedloss_bench_memory memory.cpp)
target_link_libraries(sedloss_bench_memory PRIVATE sedloss::sedloss)
target_include_directories(sedloss_bench_memory PRIVATE ${PROJECT_SOURCE_DIR}/tests)
sedloss_warnings(sedloss_bench_memory)
sedloss_warnings(sedloss_bench)
# The per-frame path of sedloss-eval (decode, per-image metrics, accumulation): needs the
# evaluation library (libpng, nlohmann-json).
if(TARGET sedloss::evaluation)
  add_executable(sedloss_bench_frame bench_main.cpp bench_frame.cpp)
  target_include_directories(sedloss_bench_frame PRIVATE ${CMAKE_CURRENT_BINARY_DIR})
  target_link_libraries(sedloss_bench_frame PRIVATE sedloss::evaluation benchmark::benchmark)
  sedloss_warnings(sedloss_bench_frame)
endif()
if(TARGET sedloss_bench_torch_reference)
  target_link_libraries(sedloss_bench PRIVATE sedloss_bench_torch_reference)
  add_executable(sedloss_bench_memory_torch memory.cpp)
  target_include_directories(sedloss_bench_memory_torch PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  target_link_libraries(sedloss_bench_memory_torch PRIVATE sedloss::sedloss
                                                           sedloss_bench_torch_reference)
  sedloss_warnings(sedloss_bench_memory_torch)
endif()
