# Sanitizers and fuzzers for dercoord's own targets (docs/fuzzing.md, scripts/test_sanitize.sh).
#
# DERCOORD_SANITIZE is a list of -fsanitize= values, e.g. "address;undefined". It instruments
# dercoord_core, dercoord_cli and dercoord_cpp_tests only: Ipopt, MUMPS, BLAS and SuiteSparse
# come from Debian uninstrumented, so ASan sees their heap (malloc is intercepted) but not
# their stack or globals. -fno-sanitize-recover makes every UBSan finding fatal, so ctest
# fails instead of printing a warning nobody reads.
set(DERCOORD_SANITIZE "" CACHE STRING
    "Sanitizers for dercoord_core, dercoord_cli and the C++ tests, e.g. address;undefined")
option(DERCOORD_BUILD_FUZZERS "Build the libFuzzer harnesses in fuzz/ (clang only)" OFF)

# The fuzzers are only useful with ASan + UBSan behind them.
if(DERCOORD_BUILD_FUZZERS AND NOT DERCOORD_SANITIZE)
  set(DERCOORD_SANITIZE address undefined)
endif()

if(DERCOORD_SANITIZE)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    message(FATAL_ERROR "DERCOORD_SANITIZE needs GCC or Clang")
  endif()
  if(DERCOORD_BUILD_PYTHON)
    # An instrumented core inside an uninstrumented python would need LD_PRELOAD of the ASan
    # runtime; the Python tests run against the normal build instead.
    message(FATAL_ERROR "DERCOORD_SANITIZE needs -DDERCOORD_BUILD_PYTHON=OFF")
  endif()
  list(JOIN DERCOORD_SANITIZE "," DERCOORD_SANITIZE_FLAGS)
  message(STATUS "dercoord: sanitizers ${DERCOORD_SANITIZE_FLAGS}")
endif()

# Instrument the given targets (those that exist) with DERCOORD_SANITIZE.
function(dercoord_apply_sanitizers)
  if(NOT DERCOORD_SANITIZE)
    return()
  endif()
  foreach(target IN LISTS ARGN)
    if(TARGET ${target})
      target_compile_options(${target} PRIVATE -fsanitize=${DERCOORD_SANITIZE_FLAGS}
                             -fno-sanitize-recover=all -fno-omit-frame-pointer -g)
      target_link_options(${target} PRIVATE -fsanitize=${DERCOORD_SANITIZE_FLAGS})
    endif()
  endforeach()
endfunction()
