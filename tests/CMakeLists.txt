# Unit tests (GoogleTest) and the node-driven integration, API and browser tests, all registered with CTest.
find_package(GTest REQUIRED)

file(GLOB CW_UNIT_SOURCES CONFIGURE_DEPENDS unit/*_test.cpp)
add_executable(cuffwatch_unit_tests ${CW_UNIT_SOURCES})
target_link_libraries(cuffwatch_unit_tests PRIVATE cuffwatch_server GTest::gtest GTest::gtest_main GTest::gmock)
target_compile_definitions(cuffwatch_unit_tests PRIVATE CUFFWATCH_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
include(GoogleTest)
gtest_discover_tests(cuffwatch_unit_tests DISCOVERY_TIMEOUT 30)
# (GCC 12's false -Warray-bounds on Eigen's small fixed-to-dynamic assignments in an AVX build: bench/CMakeLists.txt.)
set_source_files_properties(unit/dense_socp_test.cpp PROPERTIES COMPILE_OPTIONS "-Wno-array-bounds")

# Every tests/{integration,api,e2e}/*.test.mjs is one CTest test run by node's test runner against the real server.
find_program(NODE_EXECUTABLE node REQUIRED)
foreach(kind integration api e2e)
  file(GLOB files CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${kind}/*.test.mjs)
  foreach(f ${files})
    get_filename_component(name "${f}" NAME_WE)
    add_test(NAME ${kind}.${name} COMMAND ${NODE_EXECUTABLE} --test --test-reporter=spec "${f}"
             WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
    set_tests_properties(${kind}.${name} PROPERTIES
      ENVIRONMENT "CUFFWATCH_BIN=$<TARGET_FILE:cuffwatch>" TIMEOUT 600 LABELS ${kind})
  endforeach()
endforeach()

# Fuzz corpus replay: every committed input of bench/fuzz/corpus/<kind>/ goes through the fuzz entry point
# (bench/fuzz/<target>_fuzz.cpp), built with the normal compiler, on every CTest run. The real libFuzzer
# targets (clang only) are in bench/CMakeLists.txt. Built along with the unit tests.
foreach(fuzz osim_reader:osim motion_reader:motion model_file:model_file)
  string(REPLACE ":" ";" fuzz ${fuzz})
  list(GET fuzz 0 target)
  list(GET fuzz 1 corpus)
  add_executable(${target}_replay ${CMAKE_SOURCE_DIR}/bench/fuzz/${target}_fuzz.cpp ${CMAKE_SOURCE_DIR}/bench/fuzz/replay_main.cpp)
  target_link_libraries(${target}_replay PRIVATE cuffwatch_core)
  add_test(NAME fuzz.${target}.replay COMMAND ${target}_replay ${CMAKE_SOURCE_DIR}/bench/fuzz/corpus/${corpus})
  set_tests_properties(fuzz.${target}.replay PROPERTIES TIMEOUT 120 LABELS fuzz)
  add_dependencies(cuffwatch_unit_tests ${target}_replay)
endforeach()
