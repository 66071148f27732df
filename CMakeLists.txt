cmake_minimum_required(VERSION 3.18)
project(dercoord VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

if(CMAKE_PROJECT_NAME STREQUAL PROJECT_NAME)
  set(_dercoord_top ON)
else()
  set(_dercoord_top OFF)
endif()
option(DERCOORD_BUILD_TESTS "Build the C++ tests (ctest)" ${_dercoord_top})
if(SKBUILD)
  set(_dercoord_py ON)
else()
  set(_dercoord_py OFF)
endif()
option(DERCOORD_BUILD_PYTHON "Build the pybind11 module" ${_dercoord_py})
option(DERCOORD_BUILD_CLI "Build dercoord_cli" ON)

include(cmake/dercoord_deps.cmake)
include(cmake/dercoord_warnings.cmake)

# The core library: every concept of the engine, no file I/O except case_io.
file(GLOB DERCOORD_CORE_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/cpp/src/*.cpp)
add_library(dercoord_core STATIC ${DERCOORD_CORE_SOURCES})
target_include_directories(dercoord_core PUBLIC ${PROJECT_SOURCE_DIR}/cpp/include)
target_link_libraries(dercoord_core PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json
                                           dercoord::ipopt dercoord::suitesparse)
dercoord_set_warnings(dercoord_core)
# Complex arithmetic without the C99 inf/nan recovery calls (__muldc3/__divdc3): the sweep's
# values are finite by construction (checked every iteration), and this halves its cost.
include(CheckCXXCompilerFlag)
check_cxx_compiler_flag(-fcx-limited-range DERCOORD_HAVE_CX_LIMITED_RANGE)  # clang 14 lacks it
if(DERCOORD_HAVE_CX_LIMITED_RANGE)
  target_compile_options(dercoord_core PRIVATE -fcx-limited-range)
endif()

if(DERCOORD_BUILD_CLI)
  add_executable(dercoord_cli cpp/src/cli/dercoord_cli.cpp)
  target_link_libraries(dercoord_cli PRIVATE dercoord_core)
  target_compile_definitions(dercoord_cli PRIVATE DERCOORD_VERSION="${PROJECT_VERSION}")
  dercoord_set_warnings(dercoord_cli)
endif()

if(DERCOORD_BUILD_PYTHON)
  find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  file(GLOB DERCOORD_BINDING_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/cpp/src/bindings/*.cpp)
  pybind11_add_module(_core MODULE ${DERCOORD_BINDING_SOURCES})
  target_link_libraries(_core PRIVATE dercoord_core)
  target_compile_definitions(_core PRIVATE DERCOORD_VERSION="${PROJECT_VERSION}")
  install(TARGETS _core DESTINATION dercoord)
  if(DERCOORD_BUILD_CLI)
    # SKBUILD_SCRIPTS_DIR is the environment's bin/: puts dercoord_cli on PATH.
    install(TARGETS dercoord_cli DESTINATION ${SKBUILD_SCRIPTS_DIR})
  endif()
endif()

if(DERCOORD_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

# Sanitizers and fuzzers (cmake/dercoord_sanitizers.cmake), applied once every target exists.
include(cmake/dercoord_sanitizers.cmake)
dercoord_apply_sanitizers(dercoord_core dercoord_cli dercoord_cpp_tests)
if(DERCOORD_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()
