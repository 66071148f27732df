find_package(GTest CONFIG REQUIRED)
include(GoogleTest)
file(GLOB DERCOORD_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/*.cpp)
add_executable(dercoord_cpp_tests ${DERCOORD_TEST_SOURCES})
target_link_libraries(dercoord_cpp_tests PRIVATE dercoord_core GTest::gtest_main)
target_compile_definitions(dercoord_cpp_tests PRIVATE
  DERCOORD_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
  DERCOORD_CLI_PATH="$<$<TARGET_EXISTS:dercoord_cli>:$<TARGET_FILE:dercoord_cli>>")
gtest_discover_tests(dercoord_cpp_tests DISCOVERY_TIMEOUT 60)
