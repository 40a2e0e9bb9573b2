# libFuzzer targets for the file readers and the accumulator's deserialiser (clang only):
#   fuzz_read_pfm, fuzz_read_npy, fuzz_read_png8, fuzz_read_kitti_disparity,
#   fuzz_read_vkitti2_disparity, fuzz_read_png_scalar, fuzz_accumulator, fuzz_read_checkpoint
# The I/O sources (and the trainer's LibTorch-free checkpoint reader) are compiled again here
# with coverage instrumentation and ASan+UBSan.
# See fuzz/README.md for the commands (bounded runs with -max_total_time).
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(WARNING "SEDLOSS_BUILD_FUZZERS needs clang (CMAKE_CXX_COMPILER=clang++); fuzzers not built")
  return()
endif()
if(NOT TARGET sedloss::io)
  message(WARNING "fuzzers need libpng (sedloss::io); not built")
  return()
endif()
find_package(PNG REQUIRED)

set(SEDLOSS_FUZZ_FLAGS -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined -g -O1)
set(io_sources file_bytes.cpp pfm.cpp npy.cpp png.cpp disparity.cpp)
list(TRANSFORM io_sources PREPEND ${PROJECT_SOURCE_DIR}/src/io/)
add_library(sedloss_io_fuzz STATIC ${io_sources})
target_link_libraries(sedloss_io_fuzz PUBLIC sedloss::sedloss PRIVATE PNG::PNG)
target_compile_options(sedloss_io_fuzz PRIVATE ${SEDLOSS_FUZZ_FLAGS})

set(SEDLOSS_FUZZ_TARGETS)
function(sedloss_fuzz_target name reader suffix accumulator)
  add_executable(${name} fuzz_reader.cpp)
  target_compile_definitions(${name} PRIVATE SEDLOSS_FUZZ_READER=${reader} SEDLOSS_FUZZ_SUFFIX="${suffix}"
                                             SEDLOSS_FUZZ_ACCUMULATOR=${accumulator})
  target_compile_options(${name} PRIVATE ${SEDLOSS_FUZZ_FLAGS})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_libraries(${name} PRIVATE sedloss_io_fuzz PNG::PNG)
  set(SEDLOSS_FUZZ_TARGETS ${SEDLOSS_FUZZ_TARGETS} ${name} PARENT_SCOPE)
endfunction()
sedloss_fuzz_target(fuzz_read_pfm sedloss::io::read_pfm ".pfm" 0)
sedloss_fuzz_target(fuzz_read_npy sedloss::io::read_npy ".npy" 0)
sedloss_fuzz_target(fuzz_read_png8 sedloss::io::read_png8 ".png" 0)
sedloss_fuzz_target(fuzz_read_kitti_disparity sedloss::io::read_kitti_disparity ".png" 0)
sedloss_fuzz_target(fuzz_read_vkitti2_disparity sedloss::io::read_vkitti2_disparity ".png" 0)
# 8- and 16-bit gray PNGs as values (uncertainty maps, Middlebury's 8-bit ground truths)
sedloss_fuzz_target(fuzz_read_png_scalar sedloss::io::read_png_scalar ".png" 0)
sedloss_fuzz_target(fuzz_accumulator sedloss::io::read_pfm ".bin" 1)

# The trainer's checkpoint reader: zip archive + unpickler + state-dict records, no LibTorch.
find_package(ZLIB)
if(ZLIB_FOUND)
  set(checkpoint_sources zip_archive.cpp unpickler.cpp torch_save_reader.cpp)
  list(TRANSFORM checkpoint_sources PREPEND ${PROJECT_SOURCE_DIR}/examples/sednet/src/)
  add_executable(fuzz_read_checkpoint fuzz_read_checkpoint.cpp ${checkpoint_sources})
  target_include_directories(fuzz_read_checkpoint PRIVATE ${PROJECT_SOURCE_DIR}/examples/sednet/src)
  target_compile_options(fuzz_read_checkpoint PRIVATE ${SEDLOSS_FUZZ_FLAGS})
  target_link_options(fuzz_read_checkpoint PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_libraries(fuzz_read_checkpoint PRIVATE sedloss::sedloss ZLIB::ZLIB)
  list(APPEND SEDLOSS_FUZZ_TARGETS fuzz_read_checkpoint)
else()
  message(WARNING "fuzz_read_checkpoint needs zlib (Debian: zlib1g-dev); not built")
endif()

add_executable(sedloss_fuzz_seeds make_seeds.cpp)
target_link_libraries(sedloss_fuzz_seeds PRIVATE sedloss::io)
# `cmake --build . --target fuzz_seeds` writes fuzz/corpus/<target>/ in the build tree
add_custom_target(fuzz_seeds COMMAND sedloss_fuzz_seeds ${CMAKE_CURRENT_BINARY_DIR}/corpus
                  DEPENDS sedloss_fuzz_seeds COMMENT "seed corpus for the fuzzers")
