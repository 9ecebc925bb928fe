# `make lint` as tests, so that CI keeps the protos within buf's STANDARD rules and the sources
# clang-format clean (Google style, 100 columns).
set(buf "${PROJECT_SOURCE_DIR}/.tools/node_modules/.bin/buf")
add_test(NAME lint_buf COMMAND "${buf}" lint proto WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
find_program(CLANG_FORMAT clang-format REQUIRED)
add_test(NAME lint_clang_format
  COMMAND bash -c "git ls-files '*.h' '*.hpp' '*.cpp' '*.cc' '*.proto' | grep -v '^proto/google/' | xargs '${CLANG_FORMAT}' --dry-run --Werror"
  WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
set_tests_properties(lint_buf lint_clang_format PROPERTIES LABELS lint TIMEOUT 120)
