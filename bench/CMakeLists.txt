# Google Benchmark programs (JSON output via --benchmark_format=json) and the HTTP load scripts (wrk).
find_package(benchmark REQUIRED)
file(GLOB CW_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cpp)
foreach(src ${CW_BENCH_SOURCES})
  get_filename_component(name "${src}" NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE cuffwatch_server benchmark::benchmark)
  target_compile_definitions(${name} PRIVATE CUFFWATCH_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
endforeach()
# GCC 12 with AVX (an x86-64-v3 build) warns, falsely, that Eigen's assignment of a small fixed-size vector to a
# dynamic one reads a 4-wide packet past it: the assignment loop's vector path, which never runs for 2 or 3
# elements. The SOCP set-ups here are such assignments (product code avoids them: wrap_ellipsoid.cpp).
set_source_files_properties(dense_socp_bench.cpp PROPERTIES COMPILE_OPTIONS "-Wno-array-bounds")

# libFuzzer targets for the model and motion readers, when the compiler is clang (how to run them: the comment
# at the top of bench/fuzz/*_fuzz.cpp). The model sources are compiled again here with coverage
# instrumentation and the sanitizers; the replay of the committed corpus with the normal compiler is in
# tests/CMakeLists.txt (fuzz.*.replay).
if(CMAKE_CXX_COMPILER_ID MATCHES Clang)
  set(CUFFWATCH_FUZZ_SANITIZERS "address" CACHE STRING "sanitizers for the fuzz targets besides fuzzer (e.g. address,undefined)")
  file(GLOB CW_FUZZ_MODEL_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/model/*.cpp)
  add_library(cuffwatch_model_fuzz STATIC EXCLUDE_FROM_ALL ${CW_FUZZ_MODEL_SOURCES})
  target_include_directories(cuffwatch_model_fuzz PUBLIC ${CMAKE_SOURCE_DIR}/include)
  target_link_libraries(cuffwatch_model_fuzz PUBLIC Eigen3::Eigen pugixml::pugixml nlohmann_json::nlohmann_json PkgConfig::SODIUM)
  # libstdc++'s precondition checks (operator[] bounds, std::clamp's lo <= hi, ...) turn quiet UB into findings.
  target_compile_definitions(cuffwatch_model_fuzz PUBLIC _GLIBCXX_ASSERTIONS)
  target_compile_options(cuffwatch_model_fuzz PUBLIC -fsanitize=fuzzer-no-link,${CUFFWATCH_FUZZ_SANITIZERS} -fno-omit-frame-pointer)
  target_link_options(cuffwatch_model_fuzz PUBLIC -fsanitize=${CUFFWATCH_FUZZ_SANITIZERS})
  foreach(name osim_reader motion_reader model_file)
    add_executable(${name}_fuzz EXCLUDE_FROM_ALL fuzz/${name}_fuzz.cpp)
    target_link_libraries(${name}_fuzz PRIVATE cuffwatch_model_fuzz)
    target_compile_options(${name}_fuzz PRIVATE -fsanitize=fuzzer)
    target_link_options(${name}_fuzz PRIVATE -fsanitize=fuzzer)
  endforeach()
endif()
