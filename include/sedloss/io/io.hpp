#pragma once
/// \file io.hpp
/// All of sedloss::io: file formats (link sedloss::io) and the header-only colour maps.

#include "sedloss/io/colormap.hpp"
#include "sedloss/io/formats.hpp"
#include "sedloss/io/image.hpp"
