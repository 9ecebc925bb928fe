# cell_project_target(<target>): warnings as errors and the project's compile settings.
# Applied to every target the project writes; generated protobuf code is exempt.
function(cell_project_target target)
  target_compile_options(${target} PRIVATE
    -Wall -Wextra -Wpedantic -Wshadow=local -Wnon-virtual-dtor -Wcast-align
    -Woverloaded-virtual -Wnull-dereference -Wimplicit-fallthrough -Werror)
endfunction()
