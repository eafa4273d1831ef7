# Warnings on and clean for our own targets.
function(nmpc_set_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
    -Wno-sign-conversion)
  if(NMPC_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()
