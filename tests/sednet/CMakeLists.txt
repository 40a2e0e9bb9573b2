# Trainer tests: one executable per test_*.cpp, labelled "sednet" (ctest -L sednet).
if(TARGET sednet_lib)
  file(GLOB SEDNET_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
  foreach(src IN LISTS SEDNET_TESTS)
    get_filename_component(stem ${src} NAME_WE)
    sedloss_add_test(sednet_${stem} ${src} LIBS sednet_lib LABELS sednet)
    target_compile_definitions(sednet_${stem} PRIVATE
      SEDNET_REFERENCE_DIR="${PROJECT_SOURCE_DIR}/tests/data/state_dicts"
      SEDNET_DEMO_DIR="${PROJECT_SOURCE_DIR}/data/sednet-demo")
    if(TARGET sednet)
      target_compile_definitions(sednet_${stem} PRIVATE SEDNET_CLI="$<TARGET_FILE:sednet>")
    endif()
  endforeach()
endif()
