# sedloss_io: the file formats of the stereo datasets (PFM, NPY, KITTI / DrivingStereo 16-bit PNG,
# Virtual KITTI 2 depth PNG, 8-bit PNG).
#
# Why a compiled library and not headers: PNG needs libpng, a C library with a longjmp error
# model. Keeping it inside one translation unit (png.cpp) means (1) the header-only core stays
# standard-library-only and consumers who never read files never see libpng, (2) the setjmp /
# longjmp handling lives in one audited place and never meets C++ frames of user code, and (3)
# the readers are compiled once, which keeps the tools, the trainer and the tests fast to build.
# PFM and NPY need nothing but the standard library; they live here so that all readers share
# one size-bounding and error-reporting path (file_bytes.cpp).
find_package(PNG QUIET)
if(NOT PNG_FOUND)
  message(STATUS "sedloss_io: libpng not found (Debian: libpng-dev); I/O library, tools and their tests disabled")
  set(SEDLOSS_HAS_IO OFF PARENT_SCOPE)
  return()
endif()

add_library(sedloss_io file_bytes.cpp pfm.cpp npy.cpp png.cpp disparity.cpp)
add_library(sedloss::io ALIAS sedloss_io)
set_target_properties(sedloss_io PROPERTIES EXPORT_NAME io POSITION_INDEPENDENT_CODE ON)
target_link_libraries(sedloss_io PUBLIC sedloss::sedloss PRIVATE PNG::PNG)
target_compile_features(sedloss_io PUBLIC cxx_std_17)
if(COMMAND sedloss_warnings)
  sedloss_warnings(sedloss_io)
endif()
if(COMMAND sedloss_add_sanitizers)
  sedloss_add_sanitizers(sedloss_io)
endif()
install(TARGETS sedloss_io EXPORT sedlossTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
set(SEDLOSS_HAS_IO ON PARENT_SCOPE)
