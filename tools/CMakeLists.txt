# Command-line tools. cuffwatch-seed fills a database with synthetic records (benchmarks, demos).
add_executable(cuffwatch-seed seed_main.cpp)
target_link_libraries(cuffwatch-seed PRIVATE cuffwatch_core)
set_target_properties(cuffwatch-seed PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/tools")

add_executable(cuffwatch-model model_main.cpp)
target_link_libraries(cuffwatch-model PRIVATE cuffwatch_core)
set_target_properties(cuffwatch-model PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/tools")

add_executable(cuffwatch-strain strain_main.cpp)
target_link_libraries(cuffwatch-strain PRIVATE cuffwatch_core)
set_target_properties(cuffwatch-strain PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/tools")

add_executable(cuffwatch-rmr rmr_main.cpp)
target_link_libraries(cuffwatch-rmr PRIVATE cuffwatch_core)
set_target_properties(cuffwatch-rmr PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/tools")
