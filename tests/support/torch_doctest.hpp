#pragma once
// doctest for tests that use LibTorch: include this instead of <doctest/doctest.h>, in any place
// among the includes. LibTorch pulls in glog, whose CHECK macros silently replace doctest's when
// glog comes last: here torch comes first, glog's names are dropped, then doctest defines its own.

#include <torch/torch.h>

#undef CHECK
#undef CHECK_EQ
#undef CHECK_NE
#undef CHECK_LE
#undef CHECK_LT
#undef CHECK_GE
#undef CHECK_GT
#include <doctest/doctest.h>
