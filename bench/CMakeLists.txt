# Google Benchmark programs (JSON output via --benchmark_format=json) and the HTTP load scripts (wrk).
find_package(benchmark REQUIRED)
file(GLOB CW_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cpp)
foreach(src ${CW_BENCH_SOURCES})
  get_filename_component(name "${src}" NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE cuffwatch_server benchmark::benchmark)
endforeach()
