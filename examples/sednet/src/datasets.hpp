#pragma once
/// \file datasets.hpp
/// The data side of the trainer (the reference's `datasets/` package), torch-free:
///  - image.hpp: the float image, the 8-bit reader, the ImageNet normalisation;
///  - split_file.hpp: the split files (`left right [disparity]` per line);
///  - resampling.hpp: the SceneFlow protocol's image and disparity resampling;
///  - stereo_dataset.hpp: the synthetic and file datasets (SceneFlow, KITTI, Virtual KITTI 2,
///    DrivingStereo) and their preprocessing;
///  - batch_loader.hpp: the distributed sampler and the multi-threaded batch loader.

#include "batch_loader.hpp"
#include "image.hpp"
#include "resampling.hpp"
#include "split_file.hpp"
#include "stereo_dataset.hpp"
