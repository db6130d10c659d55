# The heap allocation counter (alloc_counter.h): a shared library so that it
# can be linked by tests and benchmarks or preloaded into any program.
add_library(mavloc_alloc_counter SHARED alloc_counter.cpp)
target_link_libraries(mavloc_alloc_counter PRIVATE ${CMAKE_DL_LIBS})
