# libFuzzer harnesses (docs/fuzzing.md). Clang only: libFuzzer ships with clang's runtime
# (Debian: clang + libclang-rt-14-dev). The core gets coverage instrumentation
# (-fsanitize=fuzzer-no-link) so the fuzzer sees which branches of the reader an input takes;
# ASan + UBSan come from DERCOORD_SANITIZE (cmake/dercoord_sanitizers.cmake).
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "DERCOORD_BUILD_FUZZERS needs clang (CXX=clang++)")
endif()
target_compile_options(dercoord_core PRIVATE -fsanitize=fuzzer-no-link)
# The top-level CMakeLists gives the core -fcx-limited-range for GNU|Clang, which clang 14
# (Debian 12) rejects; without it complex division is merely slower, so drop it here.
include(CheckCXXCompilerFlag)
check_cxx_compiler_flag(-fcx-limited-range DERCOORD_HAVE_CX_LIMITED_RANGE)
if(NOT DERCOORD_HAVE_CX_LIMITED_RANGE)
  get_target_property(_core_options dercoord_core COMPILE_OPTIONS)
  list(REMOVE_ITEM _core_options -fcx-limited-range)
  set_target_properties(dercoord_core PROPERTIES COMPILE_OPTIONS "${_core_options}")
endif()

foreach(harness IN ITEMS fuzz_case_reader fuzz_step)
  add_executable(${harness} ${harness}.cpp)
  target_link_libraries(${harness} PRIVATE dercoord_core)
  target_compile_options(${harness} PRIVATE -fsanitize=fuzzer)
  target_link_options(${harness} PRIVATE -fsanitize=fuzzer)
  dercoord_apply_sanitizers(${harness})
  dercoord_set_warnings(${harness})
endforeach()
