# SEDNet trainer example: GwcNet-g / GwcNet-gc / SEDNet in LibTorch, datasets, `sednet` CLI.
# Every src/*.cpp goes into one static library that the CLI and the tests link.
if(NOT TARGET sedloss::io OR NOT TARGET sedloss::evaluation)
  message(STATUS "sednet: needs sedloss::io and sedloss::evaluation (libpng, nlohmann-json); not built")
  return()
endif()
file(GLOB SEDNET_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(sednet_lib STATIC ${SEDNET_SOURCES})
target_include_directories(sednet_lib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(sednet_lib PUBLIC sedloss::torch ${TORCH_LIBRARIES})
target_compile_features(sednet_lib PUBLIC cxx_std_17)
target_link_libraries(sednet_lib PUBLIC sedloss::io sedloss::evaluation)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/main.cpp)
  add_executable(sednet main.cpp)
  target_link_libraries(sednet PRIVATE sednet_lib)
  install(TARGETS sednet RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()
