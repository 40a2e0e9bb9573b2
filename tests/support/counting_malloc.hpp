#pragma once
// Counts every heap byte of the process, for the memory measurements of bench/memory.cpp and
// tests/torch/test_memory.cpp. Include it in exactly one translation unit of an executable.
//
// It defines malloc, free, calloc, realloc, posix_memalign, aligned_alloc and memalign,
// forwarding to glibc's __libc_* entry points. Definitions in the executable take precedence
// for every shared library too (libstdc++'s operator new, libgomp, LibTorch's CPU allocator), so
// all heap traffic of the process is counted, by malloc_usable_size. glibc only (Linux).

#include <malloc.h>

#include <atomic>
#include <cerrno>
#include <cstddef>

extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void __libc_free(void*);
}

namespace counting_malloc {

inline std::atomic<long long> live_bytes{0};
inline std::atomic<long long> peak_bytes{0};

inline void count_allocation(void* p) {
  if (p == nullptr) return;
  const long long now = live_bytes.fetch_add(static_cast<long long>(malloc_usable_size(p))) +
                        static_cast<long long>(malloc_usable_size(p));
  long long peak = peak_bytes.load();
  while (now > peak && !peak_bytes.compare_exchange_weak(peak, now)) {
  }
}

inline void count_free(void* p) {
  if (p != nullptr) live_bytes.fetch_sub(static_cast<long long>(malloc_usable_size(p)));
}

/// Runs f() and returns the peak of live heap bytes above the level before it.
template <class F>
long long extra_heap_of(F&& f) {
  const long long before = live_bytes.load();
  peak_bytes.store(before);
  f();
  return peak_bytes.load() - before;
}

}  // namespace counting_malloc

extern "C" {
void* malloc(std::size_t size) {
  void* p = __libc_malloc(size);
  counting_malloc::count_allocation(p);
  return p;
}
void free(void* p) {
  counting_malloc::count_free(p);
  __libc_free(p);
}
void* calloc(std::size_t count, std::size_t size) {
  void* p = __libc_calloc(count, size);
  counting_malloc::count_allocation(p);
  return p;
}
void* realloc(void* old, std::size_t size) {
  counting_malloc::count_free(old);
  void* p = __libc_realloc(old, size);
  if (p == nullptr && old != nullptr && size != 0)
    counting_malloc::count_allocation(old);  // old block kept
  counting_malloc::count_allocation(p);
  return p;
}
void* memalign(std::size_t alignment, std::size_t size) {
  void* p = __libc_memalign(alignment, size);
  counting_malloc::count_allocation(p);
  return p;
}
void* aligned_alloc(std::size_t alignment, std::size_t size) { return memalign(alignment, size); }
int posix_memalign(void** out, std::size_t alignment, std::size_t size) {
  void* p = memalign(alignment, size);
  if (p == nullptr) return ENOMEM;
  *out = p;
  return 0;
}
}
