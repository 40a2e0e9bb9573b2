# sednet_archive: the part of the checkpoint reader that needs no LibTorch (zip archive, strict
# unpickler, torch.save state-dict records; see src/torch_save_reader.hpp). A library of its own
# so that sanitizer builds without LibTorch can test it; the fuzzers compile the same sources
# with their own flags (fuzz/CMakeLists.txt). Included from the top level and from
# examples/sednet/CMakeLists.txt; the first inclusion defines the target.
if(TARGET sednet_archive)
  return()
endif()
find_package(ZLIB QUIET)
if(NOT ZLIB_FOUND)
  message(STATUS "sednet_archive: zlib not found (Debian: zlib1g-dev); checkpoint reader not built")
  return()
endif()
set(SEDNET_ARCHIVE_SOURCES zip_archive.cpp unpickler.cpp torch_save_reader.cpp)
list(TRANSFORM SEDNET_ARCHIVE_SOURCES PREPEND ${CMAKE_CURRENT_LIST_DIR}/src/)
add_library(sednet_archive STATIC ${SEDNET_ARCHIVE_SOURCES})
target_include_directories(sednet_archive PUBLIC ${CMAKE_CURRENT_LIST_DIR}/src)
target_link_libraries(sednet_archive PUBLIC sedloss::sedloss PRIVATE ZLIB::ZLIB)
target_compile_features(sednet_archive PUBLIC cxx_std_17)
set_target_properties(sednet_archive PROPERTIES POSITION_INDEPENDENT_CODE ON)
sedloss_warnings(sednet_archive)
sedloss_add_sanitizers(sednet_archive)
