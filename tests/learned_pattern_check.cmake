# Reruns the learning of the descriptor's comparison pattern with the
# command common/features/orb.h gives and fails unless it writes
# common/features/brief_pattern.inc byte for byte (the shipped table is
# what that command makes from the repository's photographs).
#   cmake -DPROGRAM=<mavloc-learn-pattern> -DSOURCE_DIR=<repo> -DOUT=<file> -P learned_pattern_check.cmake
file(GLOB boat ${SOURCE_DIR}/tests/data/oxford/boat/img*.png)
file(GLOB bark ${SOURCE_DIR}/tests/data/oxford/bark/img*.png)
file(GLOB herz ${SOURCE_DIR}/tests/data/strecha/Herz-Jesus-P8/images/*.png)
execute_process(COMMAND ${PROGRAM} --out ${OUT} ${boat} ${bark} ${herz} RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "mavloc-learn-pattern failed (${rc})")
endif()
file(READ ${OUT} learned)
file(READ ${SOURCE_DIR}/common/features/brief_pattern.inc shipped)
if(NOT learned STREQUAL shipped)
  message(FATAL_ERROR "the learned pattern ${OUT} differs from common/features/brief_pattern.inc")
endif()
