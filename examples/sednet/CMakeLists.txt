# SEDNet trainer example: GwcNet-g / GwcNet-gc / SEDNet and LAF-Net in LibTorch, the datasets,
# the training loop, evaluation and the `sednet` CLI. The sources below go into one static
# library that the CLI and the tests link; the LibTorch-free checkpoint reader (zip_archive,
# unpickler, torch_save_reader) is the library sednet_archive (sednet_archive.cmake), which it
# links.
if(NOT TARGET sedloss::io OR NOT TARGET sedloss::evaluation)
  message(STATUS "sednet: needs sedloss::io and sedloss::evaluation (libpng, nlohmann-json); not built")
  return()
endif()
include(${CMAKE_CURRENT_SOURCE_DIR}/sednet_archive.cmake)
if(NOT TARGET sednet_archive)
  message(STATUS "sednet: needs sednet_archive (zlib); not built")
  return()
endif()
set(SEDNET_SOURCES
  # models (reference models/)
  model.cpp            # GwcNet-g / GwcNet-gc / GwcNet-gcs (SEDNet)
  lafnet.cpp           # LAF-Net and its training loss
  autograd_loss.cpp    # the SEDNet loss as the reference's autograd ops (--loss_impl autograd)
  checkpoint.cpp       # reference and sednet checkpoints, training state
  # datasets (reference datasets/)
  image.cpp            # float image, 8-bit reader, ImageNet normalisation
  split_file.cpp       # split files
  resampling.cpp       # SceneFlow resampling of images and disparities
  synthetic.cpp        # synthetic stereo pairs
  stereo_dataset.cpp   # the datasets
  batch_loader.cpp     # distributed sampler, batch loader
  # training and evaluation (reference main.py)
  distributed.cpp      # process group over c10d, local launcher
  train.cpp            # sednet train
  step_profile.cpp     # sednet train --profile
  inference.cpp        # prediction, test-set evaluation
  evaluate.cpp         # sednet eval
  infer.cpp            # sednet infer
  compare.cpp          # sednet compare
  visualize.cpp        # NPY / PFM / KITTI outputs, colour maps with colour bars
  tensorboard.cpp      # TensorBoard event files of the scalar logs
)
list(TRANSFORM SEDNET_SOURCES PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/src/)
add_library(sednet_lib STATIC ${SEDNET_SOURCES})
target_include_directories(sednet_lib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(sednet_lib PUBLIC sednet_archive sedloss::torch ${TORCH_LIBRARIES}
                                        sedloss::io sedloss::evaluation sedloss::cli)
target_compile_features(sednet_lib PUBLIC cxx_std_17)

# JPEG, PPM and BMP inputs (stb_image, Debian's libstb-dev); without it sednet reads PNG only.
find_path(SEDNET_STB_INCLUDE_DIR stb_image.h PATH_SUFFIXES stb)
find_library(SEDNET_STB_LIBRARY stb)
if(SEDNET_STB_INCLUDE_DIR AND SEDNET_STB_LIBRARY)
  target_include_directories(sednet_lib PRIVATE ${SEDNET_STB_INCLUDE_DIR})
  target_link_libraries(sednet_lib PRIVATE ${SEDNET_STB_LIBRARY})
  target_compile_definitions(sednet_lib PRIVATE SEDNET_WITH_STB)
else()
  message(STATUS "sednet: stb_image not found (libstb-dev); inputs are PNG only")
endif()

add_executable(sednet main.cpp)
target_link_libraries(sednet PRIVATE sednet_lib)
install(TARGETS sednet RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
