# Trainer tests: one executable per file below, labelled "sednet" (ctest -L sednet). A new
# test_*.cpp is added to this list.
if(TARGET sednet_archive)
  find_package(ZLIB REQUIRED)  # the checkpoint tests write zip files themselves
endif()
if(TARGET sednet_lib)
  set(sednet_tests test_checkpoint.cpp test_checkpoint_limits.cpp test_cli.cpp test_compare.cpp
      test_data.cpp test_distributed.cpp test_infer.cpp test_lafnet.cpp test_model.cpp test_profile.cpp test_resume.cpp
      test_synthetic.cpp test_train.cpp)
  foreach(src IN LISTS sednet_tests)
    get_filename_component(stem ${src} NAME_WE)
    sedloss_add_test(sednet_${stem} ${src} LIBS sednet_lib ZLIB::ZLIB LABELS sednet)
    target_compile_definitions(sednet_${stem} PRIVATE
      SEDNET_REFERENCE_DIR="${PROJECT_SOURCE_DIR}/tests/data/state_dicts"
      SEDNET_DEMO_DIR="${PROJECT_SOURCE_DIR}/data/sednet-demo"
      SEDNET_CHECKPOINT_CORPUS="${PROJECT_SOURCE_DIR}/fuzz/corpus/fuzz_read_checkpoint")
    if(TARGET sednet)
      target_compile_definitions(sednet_${stem} PRIVATE SEDNET_CLI="$<TARGET_FILE:sednet>")
    endif()
  endforeach()
endif()

# The LibTorch-free checkpoint reader, also in builds without LibTorch (sanitizer builds).
if(TARGET sednet_archive)
  sedloss_add_test(sednet_test_archive archive/test_archive.cpp LIBS sednet_archive ZLIB::ZLIB
                   LABELS sednet)
  target_compile_definitions(sednet_test_archive PRIVATE
    SEDNET_CHECKPOINT_CORPUS="${PROJECT_SOURCE_DIR}/fuzz/corpus/fuzz_read_checkpoint")
endif()
