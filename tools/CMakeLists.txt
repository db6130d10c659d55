# Command-line tools. Each tool is tools/<name>_main.cpp -> bin/mavloc-<name>;
# its library code lives in the folder whose stage it is.
add_executable(mavloc-geo geo_main.cpp)
target_link_libraries(mavloc-geo PRIVATE mavloc_common)
