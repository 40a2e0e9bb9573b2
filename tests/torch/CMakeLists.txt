# LibTorch adapter tests (label "torch"); only when the adapter is built.
if(TARGET sedloss_torch)
  find_package(Threads REQUIRED)
  sedloss_add_test(sedloss_test_torch_sed_loss test_sed_loss.cpp
                   LIBS sedloss::torch Threads::Threads LABELS torch)
  sedloss_add_test(sedloss_test_torch_memory test_memory.cpp LIBS sedloss::torch LABELS torch)
endif()
