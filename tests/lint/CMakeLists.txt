# `make lint` as tests, so that CI keeps the protos within buf's STANDARD rules and the sources
# clang-format clean (Google style, 100 columns).
set(buf "${PROJECT_SOURCE_DIR}/.tools/node_modules/.bin/buf")
add_test(NAME lint_buf COMMAND "${buf}" lint proto WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
find_program(CLANG_FORMAT clang-format REQUIRED)
add_test(NAME lint_clang_format
  COMMAND bash -c "git ls-files '*.h' '*.hpp' '*.cpp' '*.cc' '*.proto' | grep -v '^proto/google/' | xargs '${CLANG_FORMAT}' --dry-run --Werror"
  WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
set_tests_properties(lint_buf lint_clang_format PROPERTIES LABELS lint TIMEOUT 120)

# The one-way dependency rule (docs/architecture.md), and a self-test that it catches a planted
# violation of each rule.
add_test(NAME lint_layering COMMAND ${CELL_PYTHON} -B "${CMAKE_CURRENT_SOURCE_DIR}/check_layering.py"
  "${PROJECT_SOURCE_DIR}")
add_test(NAME lint_layering_self_test
  COMMAND ${CELL_PYTHON} -B "${CMAKE_CURRENT_SOURCE_DIR}/check_layering.py" --self-test)
set_tests_properties(lint_layering lint_layering_self_test PROPERTIES LABELS lint TIMEOUT 60)

# clang-tidy with the repository's .clang-tidy over the project's sources, clean.
find_program(RUN_CLANG_TIDY run-clang-tidy REQUIRED)
add_test(NAME lint_clang_tidy
  COMMAND bash "${CMAKE_CURRENT_SOURCE_DIR}/run_clang_tidy.sh" "${PROJECT_SOURCE_DIR}"
          "${PROJECT_BINARY_DIR}")
set_tests_properties(lint_clang_tidy PROPERTIES LABELS lint TIMEOUT 1800)

# The tidy test's own check: clang-tidy with the repository's .clang-tidy must fail on a file with
# planted violations, naming them.
find_program(CLANG_TIDY clang-tidy REQUIRED)
add_test(NAME lint_clang_tidy_self_test
  COMMAND bash -c "out=$('${CLANG_TIDY}' --warnings-as-errors='*' '${CMAKE_CURRENT_SOURCE_DIR}/tidy_planted.cpp' -- -std=c++20 2>&1); rc=$?; echo \"$out\"; [ $rc -ne 0 ] && grep -q \"class 'lease_keeper'\" <<<\"$out\" && grep -q \"namespace 'Planted'\" <<<\"$out\" && grep -q \"private member 'name'\" <<<\"$out\" && grep -q performance-unnecessary-value-param <<<\"$out\""
  WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
set_tests_properties(lint_clang_tidy_self_test PROPERTIES LABELS lint TIMEOUT 120)
