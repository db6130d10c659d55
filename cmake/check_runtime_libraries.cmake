# Checks the shared libraries of the built mavloc-localize:
#   cmake -DPROGRAM=<path> -DMAX_LIBRARIES=<n> -DPENDING=<a|b> -P check_runtime_libraries.cmake
# Fails if the program itself needs (ELF NEEDED) a library a companion
# computer should not carry, or, once nothing is pending, if the loader's
# whole closure (ldd) names one of them or holds more than MAX_LIBRARIES
# (0: count not checked). PENDING: OpenCV modules still allowed directly
# (their own closure is large, so the closure checks wait for them to go).
if(NOT EXISTS "${PROGRAM}")
  message(FATAL_ERROR "check_runtime_libraries: ${PROGRAM} does not exist")
endif()
set(forbidden "libopencv_(videoio|highgui|calib3d|flann|dnn|ml|objdetect|photo|stitching|video|features2d|imgcodecs)\\.|libproj\\.|libsqlite3|libGeographic|libgdal|libgdcm|libgst|libav(codec|format|util|device)|libswscale|libX11|libembree|libOpenImageIO|libOpenEXR|libImath|libmysqlclient|libmariadb|libpq\\.")
if(PENDING)
  string(REPLACE "|" ";" pending_list "${PENDING}")
  foreach(p IN LISTS pending_list)
    string(REPLACE "|${p}" "" forbidden "${forbidden}")
  endforeach()
endif()

execute_process(COMMAND readelf -d "${PROGRAM}" OUTPUT_VARIABLE dynamic RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "check_runtime_libraries: readelf -d ${PROGRAM} failed")
endif()
string(REGEX MATCHALL "Shared library: \\[[^]]+\\]" needed "${dynamic}")
foreach(n IN LISTS needed)
  if(n MATCHES "${forbidden}")
    message(FATAL_ERROR "check_runtime_libraries: ${PROGRAM} needs ${n}: not a library of the onboard runtime")
  endif()
endforeach()
list(LENGTH needed num_needed)

execute_process(COMMAND ldd "${PROGRAM}" OUTPUT_VARIABLE closure RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "check_runtime_libraries: ldd ${PROGRAM} failed")
endif()
string(REGEX REPLACE "\n$" "" closure "${closure}")
string(REPLACE "\n" ";" closure "${closure}")
list(LENGTH closure num_loaded)
if(NOT PENDING)
  foreach(l IN LISTS closure)
    if(l MATCHES "${forbidden}")
      message(FATAL_ERROR "check_runtime_libraries: ${PROGRAM} loads ${l}: not a library of the onboard runtime")
    endif()
  endforeach()
  if(MAX_LIBRARIES GREATER 0 AND num_loaded GREATER MAX_LIBRARIES)
    message(FATAL_ERROR "check_runtime_libraries: ${PROGRAM} loads ${num_loaded} shared libraries (ldd), "
      "at most ${MAX_LIBRARIES} allowed")
  endif()
endif()
message(STATUS "check_runtime_libraries: ${PROGRAM}: ${num_needed} needed, ${num_loaded} loaded (ldd)")
