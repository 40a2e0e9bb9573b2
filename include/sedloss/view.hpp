#pragma once
/// \file view.hpp
/// `sedloss::span`: the pointer + extent view every core function takes.
/// A default-constructed (empty) span passed as an optional output means "not needed".

#include <array>
#include <cstddef>
#include <cstdint>
#include <type_traits>
#include <vector>

namespace sedloss {

/// Non-owning view of `size()` contiguous elements of type `T` (C++17 stand-in for std::span).
template <class T>
class span {
 public:
  using element_type = T;
  using value_type = std::remove_cv_t<T>;
  using size_type = std::size_t;

  constexpr span() noexcept = default;
  constexpr span(T* data, std::size_t size) noexcept : data_(data), size_(size) {}

  /// From any contiguous container with data()/size() (std::vector, std::array, ...).
  template <class Container, class = std::enable_if_t<std::is_convertible_v<
                                 decltype(std::declval<Container&>().data()), T*>>>
  constexpr span(Container& c) noexcept : data_(c.data()), size_(c.size()) {}  // NOLINT
  template <class Container,
            class = std::enable_if_t<
                std::is_convertible_v<decltype(std::declval<const Container&>().data()), T*>>,
            class = void>
  constexpr span(const Container& c) noexcept : data_(c.data()), size_(c.size()) {}  // NOLINT

  /// span<T> converts to span<const T>.
  template <class U, class = std::enable_if_t<std::is_convertible_v<U (*)[], T (*)[]>>>
  constexpr span(span<U> other) noexcept : data_(other.data()), size_(other.size()) {}  // NOLINT

  constexpr T* data() const noexcept { return data_; }
  constexpr std::size_t size() const noexcept { return size_; }
  constexpr bool empty() const noexcept { return size_ == 0; }
  constexpr T& operator[](std::size_t i) const noexcept { return data_[i]; }
  constexpr T* begin() const noexcept { return data_; }
  constexpr T* end() const noexcept { return data_ + size_; }
  constexpr span subspan(std::size_t offset, std::size_t count) const noexcept {
    return span(data_ + offset, count);
  }

 private:
  T* data_ = nullptr;
  std::size_t size_ = 0;
};

/// Validity mask: nonzero = the pixel takes part. An empty mask means "use the
/// ground-truth rule `0 < gt < max_disp`".
using mask_view = span<const std::uint8_t>;

}  // namespace sedloss
