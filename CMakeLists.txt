cmake_minimum_required(VERSION 3.25)
project(cuffwatch VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

# Where the server finds web/ when no config key says otherwise: the source tree for a build-tree run;
# the Dockerfile installs web/ and passes its own path.
set(CUFFWATCH_WEB_ROOT "${CMAKE_SOURCE_DIR}/web" CACHE PATH "default web root compiled into the server")
# Likewise the shipped model files (data/models), registered as builtin models on every start.
set(CUFFWATCH_MODELS_DIR "${CMAKE_SOURCE_DIR}/data/models" CACHE PATH "default builtin-models folder compiled into the server")

find_package(PkgConfig REQUIRED)
find_package(Threads REQUIRED)
find_package(Boost 1.74 REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(pugixml REQUIRED)
pkg_check_modules(SODIUM REQUIRED IMPORTED_TARGET libsodium)
# Ipopt 3.11 + MUMPS (coinor-libipopt-dev): the opt area's NLP solver; its headers stay private to src/opt.
pkg_check_modules(IPOPT REQUIRED IMPORTED_TARGET ipopt)
# OpenCV 4 (core, imgproc, imgcodecs): zones' contours, ellipse fits and distance transforms, PNG. Debian ships
# OpenCVConfig.cmake and opencv4.pc only in the all-modules libopencv-dev, so the three libraries are found
# directly; headers are SYSTEM (they warn under C++20).
find_path(OPENCV_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4 REQUIRED)
add_library(cuffwatch_opencv INTERFACE)
target_include_directories(cuffwatch_opencv SYSTEM INTERFACE "${OPENCV_INCLUDE_DIR}")
foreach(cv_module core imgproc imgcodecs)
  find_library(OPENCV_${cv_module}_LIBRARY opencv_${cv_module} REQUIRED)
  target_link_libraries(cuffwatch_opencv INTERFACE "${OPENCV_${cv_module}_LIBRARY}")
endforeach()
# Ceres 2.1 (libceres-dev): bounded least squares for the maps' sum-of-Gaussians fits; private to src/maps.
find_package(Ceres 2.0 REQUIRED)

add_compile_options(-Wall -Wextra -Wpedantic -Wshadow -Wno-unused-parameter)

# The instruction set. x86-64-v3 (AVX2, FMA, BMI2: Intel since 2013, AMD since 2015) lets Eigen's fixed-size and
# dual-number arithmetic take 4-wide packets and fused multiply-adds everywhere: the musculoskeletal core's lengths
# and moment arms are 5-6 % faster than a build for any x86-64. x86-64-v4 (AVX-512 on top: Intel's server
# processors since 2017, AMD's since 2022; not Intel's desktop and laptop ones since 2021) gives the compiler 32
# vector registers and takes another 1-5 % off them (docs/performance.md). `auto` (the default) picks the highest of
# the three the build machine has; name the level to build for another machine (an image or package for other
# processors: x86-64-v3, or x86-64 for any). A build started on a processor without its level stops with a message
# saying so (src/common/instruction_set_guard.cpp). Results of the levels differ by rounding only: x86-64 from the
# others where FMA rounds once; v3 and v4 give the same paths to the bit, and may differ where Eigen sums dynamic-size
# vectors (in wider packets with AVX-512).
set(CUFFWATCH_X86_LEVEL "auto" CACHE STRING
    "x86-64 level to build for: auto (the build machine's: x86-64-v4, x86-64-v3 or x86-64), x86-64, x86-64-v3, x86-64-v4")
set_property(CACHE CUFFWATCH_X86_LEVEL PROPERTY STRINGS auto x86-64 x86-64-v3 x86-64-v4)
set(CW_X86_LEVEL "")
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  if(CUFFWATCH_X86_LEVEL STREQUAL "auto")
    try_run(CW_X86_PROBE_RUN CW_X86_PROBE_COMPILE "${CMAKE_BINARY_DIR}/x86_level_probe" "${CMAKE_SOURCE_DIR}/cmake/x86_level_probe.cpp"
            RUN_OUTPUT_VARIABLE CW_X86_PROBED)
    if(CW_X86_PROBE_COMPILE AND CW_X86_PROBE_RUN EQUAL 0 AND CW_X86_PROBED MATCHES "^x86-64(-v[34])?$")
      set(CW_X86_LEVEL "${CW_X86_PROBED}")
    else()
      set(CW_X86_LEVEL x86-64)
    endif()
  elseif(CUFFWATCH_X86_LEVEL MATCHES "^x86-64(-v[34])?$")
    set(CW_X86_LEVEL "${CUFFWATCH_X86_LEVEL}")
  else()
    message(FATAL_ERROR "CUFFWATCH_X86_LEVEL: '${CUFFWATCH_X86_LEVEL}' is not one of auto, x86-64, x86-64-v3, x86-64-v4")
  endif()
  message(STATUS "cuffwatch: building for ${CW_X86_LEVEL} (CUFFWATCH_X86_LEVEL=${CUFFWATCH_X86_LEVEL})")
  if(CW_X86_LEVEL STREQUAL "x86-64-v3")
    add_compile_options(-march=x86-64-v3)
    add_compile_definitions(CUFFWATCH_REQUIRE_X86_64_V3)
  elseif(CW_X86_LEVEL STREQUAL "x86-64-v4")
    add_compile_options(-march=x86-64-v4)
    add_compile_definitions(CUFFWATCH_REQUIRE_X86_64_V4)
    # GCC 12 warns that its own AVX-512 intrinsics read an uninitialised variable (their _mm512_undefined_* operand,
    # GCC bug 105593, fixed in 13) wherever Eigen's AVX-512 packets are inlined: hundreds of false warnings in the
    # dense linear algebra. Silenced for that compiler and level only.
    if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
      add_compile_options(-Wno-uninitialized -Wno-maybe-uninitialized)
    endif()
  endif()
endif()

# The embedded defaults: config/cuffwatch.json compiled into the binary, so the server runs without the file.
set(CW_GENERATED "${CMAKE_BINARY_DIR}/generated")
file(READ "${CMAKE_SOURCE_DIR}/config/cuffwatch.json" CW_DEFAULT_CONFIG_JSON)
configure_file(cmake/default_config.cpp.in "${CW_GENERATED}/default_config.cpp" @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${CMAKE_SOURCE_DIR}/config/cuffwatch.json")
configure_file(cmake/build_info.hpp.in "${CW_GENERATED}/cuffwatch/build_info.hpp" @ONLY)

file(GLOB CW_MIGRATION_FILES CONFIGURE_DEPENDS "${CMAKE_SOURCE_DIR}/migrations/*.sql")
add_custom_command(OUTPUT "${CW_GENERATED}/embedded_migrations.cpp"
  COMMAND ${CMAKE_COMMAND} -DMIGRATIONS_DIR=${CMAKE_SOURCE_DIR}/migrations -DOUT=${CW_GENERATED}/embedded_migrations.cpp
          -P ${CMAKE_SOURCE_DIR}/cmake/embed_migrations.cmake
  DEPENDS ${CW_MIGRATION_FILES} "${CMAKE_SOURCE_DIR}/cmake/embed_migrations.cmake")

# ---- the core library -------------------------------------------------------------------------
file(GLOB_RECURSE CW_CORE_SOURCES CONFIGURE_DEPENDS src/*.cpp)
list(FILTER CW_CORE_SOURCES EXCLUDE REGEX ".*/instruction_set_guard\\.cpp$")   # (each program's own: see below)
add_library(cuffwatch_core STATIC ${CW_CORE_SOURCES} "${CW_GENERATED}/default_config.cpp" "${CW_GENERATED}/embedded_migrations.cpp")
target_include_directories(cuffwatch_core PUBLIC include "${CW_GENERATED}")
target_link_libraries(cuffwatch_core PUBLIC nlohmann_json::nlohmann_json SQLite::SQLite3 PkgConfig::SODIUM Threads::Threads
  Eigen3::Eigen pugixml::pugixml)
target_link_libraries(cuffwatch_core PRIVATE PkgConfig::IPOPT Ceres::ceres)
target_link_libraries(cuffwatch_core PUBLIC cuffwatch_opencv)
# zlib: the slice renderer writes its PNGs itself (src/maps/render.cpp says why).
find_package(ZLIB REQUIRED)
target_link_libraries(cuffwatch_core PUBLIC ZLIB::ZLIB)
target_compile_definitions(cuffwatch_core PRIVATE CUFFWATCH_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
# Every program that links the core checks the processor first (see CUFFWATCH_X86_LEVEL above).
target_sources(cuffwatch_core INTERFACE "${CMAKE_SOURCE_DIR}/src/common/instruction_set_guard.cpp")
# The ellipsoid wrap's fan (298 Newton solves per wrap) gains 10-15 % from -O3; the numbers are bit-identical
# (no fast-math). -fno-math-errno lets its square roots be SIMD instructions (errno is never read). The fan's loops
# have versions for AVX-512 (x86-64-v4), AVX2 and the build's baseline, chosen at load time, and -ffp-contract=off
# keeps any of them from fusing multiply-adds the others cannot: every version gives the same bits, whatever
# CUFFWATCH_X86_LEVEL is.
set_source_files_properties(src/model/wrap_ellipsoid.cpp PROPERTIES COMPILE_OPTIONS "-O3;-fno-math-errno;-ffp-contract=off")
# The .osim reader's rotation matrices go into the shipped model files (data/models, a test checks they are a fresh
# conversion): no contraction there, so they have the same bits whatever CUFFWATCH_X86_LEVEL is.
set_source_files_properties(src/model/osim_reader.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
# The wraps' dual numbers (Eigen's AutoDiff, 6 derivatives) are small inline functions that GCC's default growth
# limits leave as calls in these large functions (a quarter of the moment-arm time); larger limits inline them.
# Same operations, same numbers.
set(CW_WRAP_INLINING "--param=inline-unit-growth=400;--param=large-function-growth=400;--param=max-inline-insns-single=2000;--param=max-inline-insns-auto=200")
set_property(SOURCE src/model/wrap_ellipsoid.cpp APPEND PROPERTY COMPILE_OPTIONS ${CW_WRAP_INLINING})
set_property(SOURCE src/model/wrap_cylinder.cpp src/model/wrap_sphere.cpp src/model/geometry_path.cpp PROPERTY COMPILE_OPTIONS
             ${CW_WRAP_INLINING})
# The path builder and the kinematics under it (the wrap frames, point Jacobians and dual seeds around each wrap,
# the body poses) gain the same way: -O3 and -fno-math-errno for both, and the larger limits for kinematics.cpp
# too, where Eigen's transform products and inverses, and the Jacobian walks' products, stayed calls (3-4 % of
# the rotator cuff's moment-arm time). Same operations, same numbers (the path sweeps: not one value differs).
set_property(SOURCE src/model/geometry_path.cpp src/model/kinematics.cpp APPEND PROPERTY COMPILE_OPTIONS "-O3;-fno-math-errno")
set_property(SOURCE src/model/kinematics.cpp APPEND PROPERTY COMPILE_OPTIONS ${CW_WRAP_INLINING})
# And the joints' motion and the functions that drive them (forward kinematics' share of every path benchmark):
# about 1 % of the moment-arm benchmarks, the same numbers. And the cylinder and the sphere: the cylinder is 11 %
# of the rotator cuff's moment-arm time; -O3 takes the scaled model's 22 from 20.0 to 19.7-19.8 µs and the cuff's 8
# from 10.1-10.2 to 10.0-10.1 µs (x86-64-v3). With FMA in the build, -O3 contracts some products differently: the
# paths move by rounding (lengths ≤ 2.4e-14 m, dl/dq ≤ 3.0e-12 m/rad over 6,000 random poses × 3 models).
set_property(SOURCE src/model/joint_motion.cpp src/model/function.cpp src/model/wrap_cylinder.cpp src/model/wrap_sphere.cpp APPEND PROPERTY COMPILE_OPTIONS "-O3;-fno-math-errno"
             ${CW_WRAP_INLINING})

# ---- the server ---------------------------------------------------------------------------------
file(GLOB_RECURSE CW_SERVER_SOURCES CONFIGURE_DEPENDS server/*.cpp)
list(FILTER CW_SERVER_SOURCES EXCLUDE REGEX ".*/main\\.cpp$")
add_library(cuffwatch_server STATIC ${CW_SERVER_SOURCES})
target_include_directories(cuffwatch_server PUBLIC server)
target_link_libraries(cuffwatch_server PUBLIC cuffwatch_core Boost::headers)
target_compile_definitions(cuffwatch_server PUBLIC BOOST_ASIO_NO_DEPRECATED BOOST_BEAST_USE_STD_STRING_VIEW
  PRIVATE CUFFWATCH_WEB_ROOT="${CUFFWATCH_WEB_ROOT}" CUFFWATCH_MODELS_DIR="${CUFFWATCH_MODELS_DIR}")

add_executable(cuffwatch server/main.cpp)
target_link_libraries(cuffwatch PRIVATE cuffwatch_server)
set_target_properties(cuffwatch PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/server")
install(TARGETS cuffwatch RUNTIME DESTINATION bin)
install(DIRECTORY web/ DESTINATION share/cuffwatch/web)
install(DIRECTORY data/models/ DESTINATION share/cuffwatch/models FILES_MATCHING PATTERN "*.cwmodel.json" PATTERN "README.md")

add_subdirectory(tools)

# ---- tests and benches --------------------------------------------------------------------------
include(CTest)
if(BUILD_TESTING)
  add_subdirectory(tests)
endif()
option(CUFFWATCH_BUILD_BENCH "build the Google Benchmark programs" ON)
if(CUFFWATCH_BUILD_BENCH)
  add_subdirectory(bench)
endif()
