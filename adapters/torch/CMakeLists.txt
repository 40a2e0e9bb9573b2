# sedloss::torch — LibTorch adapter (autograd Functions and the SEDLoss module).
# Built by the top-level CMakeLists.txt when find_package(Torch) succeeded.
add_library(sedloss_torch
  src/options.cpp      # SEDLossOptions -> the core's options, checked by the core
  src/fused_path.cpp   # one scale on CPU tensors: the core's fused kernels
  src/aten_path.cpp    # one scale on any device: ATen tensor ops
  src/functions.cpp    # autograd Functions and the functional interface
  src/module.cpp)      # the SEDLoss module (multi-scale total)
add_library(sedloss::torch ALIAS sedloss_torch)
target_include_directories(sedloss_torch PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
# Torch's imported target, not ${TORCH_LIBRARIES}: that list holds absolute library paths
# (libc10.so), which the exported target would carry into every consumer's build.
target_link_libraries(sedloss_torch PUBLIC sedloss::sedloss torch)
target_compile_features(sedloss_torch PUBLIC cxx_std_17)
set_target_properties(sedloss_torch PROPERTIES POSITION_INDEPENDENT_CODE ON)
sedloss_warnings(sedloss_torch)
set_target_properties(sedloss_torch PROPERTIES EXPORT_NAME torch)

# Installed as the optional package component `torch`: find_package(sedloss COMPONENTS torch).
install(TARGETS sedloss_torch EXPORT sedlossTorchTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/sedloss/torch DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/sedloss)
install(EXPORT sedlossTorchTargets NAMESPACE sedloss:: FILE sedlossTorchTargets.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/sedloss)
