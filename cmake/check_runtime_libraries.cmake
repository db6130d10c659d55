# Checks the shared libraries of the built mavloc-localize:
#   cmake -DPROGRAM=<path> -DMAX_LIBRARIES=<n> [-DEMULATOR=<command>] -P check_runtime_libraries.cmake
# Fails if the program itself needs (ELF NEEDED) a library a companion
# computer should not carry, if the loader's whole closure (ldd) names one
# of them, or if it holds more than MAX_LIBRARIES (0: count not checked).
# A cross-built program (EMULATOR: the emulator command, '|' between its
# words) has its closure listed by its own loader run under the emulator
# (`<emulator> <interpreter> --list <program>`, what ldd does natively).
#
# libX11 is not among them: Debian's OpenCV core is built with OpenGL
# interoperability and so loads libGLX and through it libX11 (and libxcb);
# the runtime calls none of it and opens no display.
if(NOT EXISTS "${PROGRAM}")
  message(FATAL_ERROR "check_runtime_libraries: ${PROGRAM} does not exist")
endif()
set(forbidden "libopencv_(videoio|highgui|calib3d|flann|dnn|ml|objdetect|photo|stitching|video|features2d|imgcodecs)\\.|libproj\\.|libsqlite3|libGeographic|libgdal|libgdcm|libgst|libav(codec|format|util|device)|libswscale|libembree|libOpenImageIO|libOpenEXR|libImath|libmysqlclient|libmariadb|libpq\\.")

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

if(EMULATOR)
  string(REPLACE "|" ";" emulator "${EMULATOR}")
  execute_process(COMMAND readelf -l "${PROGRAM}" OUTPUT_VARIABLE headers RESULT_VARIABLE rc)
  if(NOT rc EQUAL 0 OR NOT headers MATCHES "Requesting program interpreter: ([^]]+)\\]")
    message(FATAL_ERROR "check_runtime_libraries: no program interpreter in ${PROGRAM}")
  endif()
  set(list_libraries ${emulator} ${CMAKE_MATCH_1} --list "${PROGRAM}")
else()
  set(list_libraries ldd "${PROGRAM}")
endif()
execute_process(COMMAND ${list_libraries} OUTPUT_VARIABLE closure RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  string(JOIN " " shown ${list_libraries})
  message(FATAL_ERROR "check_runtime_libraries: ${shown} failed")
endif()
string(REGEX REPLACE "\n$" "" closure "${closure}")
string(REPLACE "\n" ";" closure "${closure}")
list(LENGTH closure num_loaded)
foreach(l IN LISTS closure)
  if(l MATCHES "${forbidden}")
    message(FATAL_ERROR "check_runtime_libraries: ${PROGRAM} loads ${l}: not a library of the onboard runtime")
  endif()
endforeach()
if(MAX_LIBRARIES GREATER 0 AND num_loaded GREATER MAX_LIBRARIES)
  message(FATAL_ERROR "check_runtime_libraries: ${PROGRAM} loads ${num_loaded} shared libraries (ldd), "
    "at most ${MAX_LIBRARIES} allowed")
endif()
message(STATUS "check_runtime_libraries: ${PROGRAM}: ${num_needed} needed, ${num_loaded} loaded (ldd)")
