# Colour maps are header-only; the file formats need sedloss::io (libpng).
sedloss_add_test(sedloss_test_colormap test_colormap.cpp LABELS io)
if(TARGET sedloss::io)
  sedloss_add_test(sedloss_test_io test_io.cpp LIBS sedloss::io LABELS io)
  target_compile_definitions(sedloss_test_io PRIVATE
    SEDLOSS_DEMO_DIR="${PROJECT_SOURCE_DIR}/data/sednet-demo")
endif()
