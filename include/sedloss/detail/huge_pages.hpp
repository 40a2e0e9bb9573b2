#pragma once
/// \file huge_pages.hpp
/// A hint that a large buffer about to be filled once should be backed by transparent huge
/// pages (Linux, THP in "madvise" mode, the common default): one page fault per 2 MiB instead
/// of per 4 KiB. First touch of fresh memory is otherwise a visible part of filling hundreds of
/// megabytes (the exact accumulator's pooled pixels). No effect elsewhere, or when the kernel
/// declines; the contents are never affected.

#include <cstddef>
#include <cstdint>

#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace sedloss::detail {

inline void advise_huge_pages(const void* data, std::size_t bytes) noexcept {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  constexpr std::uintptr_t huge = std::uintptr_t{2} << 20;
  const auto begin = reinterpret_cast<std::uintptr_t>(data);
  const std::uintptr_t first = (begin + huge - 1) & ~(huge - 1),
                       last = (begin + bytes) & ~(huge - 1);
  if (data != nullptr && last > first)  // the whole huge pages inside the buffer
    (void)madvise(reinterpret_cast<void*>(first), last - first, MADV_HUGEPAGE);
#else
  (void)data;
  (void)bytes;
#endif
}

}  // namespace sedloss::detail
