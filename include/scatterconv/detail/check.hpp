// Error reporting: every bad input becomes a std::invalid_argument whose message names the
// operator, the field and the offending value.
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

namespace scatterconv::detail {

template <class... Parts>
std::string concat(Parts&&... parts) {
  std::ostringstream s;
  (s << ... << std::forward<Parts>(parts));
  return s.str();
}

template <class... Parts>
[[noreturn]] void fail(const char* where, Parts&&... parts) {
  throw std::invalid_argument(concat("scatterconv::", where, ": ", std::forward<Parts>(parts)...));
}

}  // namespace scatterconv::detail

namespace scatterconv::detail {

// Keeps T deducible from the tensor alone, so that `nullptr` works as a bias argument.
template <class T>
struct identity {
  using type = T;
};
template <class T>
using identity_t = typename identity<T>::type;

}  // namespace scatterconv::detail
