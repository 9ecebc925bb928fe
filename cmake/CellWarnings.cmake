# cell_project_target(<target>): warnings as errors and the project's compile settings.
# Applied to every target the project writes; generated protobuf code is exempt.
function(cell_project_target target)
  target_compile_options(${target} PRIVATE
    -Wall -Wextra -Wpedantic -Wshadow=local -Wnon-virtual-dtor -Wcast-align
    -Woverloaded-virtual -Wimplicit-fallthrough -Werror
    # g++ 12 warns on designated initializers that leave defaulted members out (fixed in 13).
    -Wno-missing-field-initializers)
endfunction()
