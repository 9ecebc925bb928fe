// Planted violations of the house style for the lint_clang_tidy_self_test: clang-tidy with the
// repository's .clang-tidy must report each (and so fail), or the tidy test proves nothing.
// Not part of any build.

#include <string>

namespace Planted {  // namespace not lower_case

class lease_keeper {  // class not UpperCamel
 public:
  explicit lease_keeper(std::string name) : name(name) {}  // copied, not moved

 private:
  std::string name;  // private member without the trailing underscore
};

}  // namespace Planted
