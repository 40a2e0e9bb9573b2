if(TARGET sedloss::io)
  sedloss_add_test(sedloss_test_io test_io.cpp LIBS sedloss::io LABELS io)
  sedloss_add_test(sedloss_test_colormap test_colormap.cpp LABELS io)
endif()
