# The independent MAVLink decoder of the link tests: node-mavlink
# (package.json, package-lock.json here), installed into the build tree with
# `npm ci` (tools/setup.sh installs node and npm). mavlink_link_test runs
# check_capture.js with it.
find_program(MAVLOC_NPM npm REQUIRED)
find_program(MAVLOC_NODE node REQUIRED)
set(MAVLOC_NODE_DIR ${CMAKE_BINARY_DIR}/node_mavlink)
set(MAVLOC_NODE_STAMP ${MAVLOC_NODE_DIR}/node_modules/.package-lock.json)
file(MAKE_DIRECTORY ${MAVLOC_NODE_DIR})
add_custom_command(OUTPUT ${MAVLOC_NODE_STAMP}
  COMMAND ${CMAKE_COMMAND} -E copy ${CMAKE_CURRENT_LIST_DIR}/package.json ${CMAKE_CURRENT_LIST_DIR}/package-lock.json
          ${MAVLOC_NODE_DIR}
  COMMAND ${MAVLOC_NPM} ci --no-audit --no-fund --loglevel=error
  WORKING_DIRECTORY ${MAVLOC_NODE_DIR}
  DEPENDS ${CMAKE_CURRENT_LIST_DIR}/package.json ${CMAKE_CURRENT_LIST_DIR}/package-lock.json
  COMMENT "npm ci: node-mavlink for the MAVLink link tests")
add_custom_target(node_mavlink ALL DEPENDS ${MAVLOC_NODE_STAMP})
if(TARGET mavlink_link_test)
  add_dependencies(mavlink_link_test node_mavlink)
  foreach(program mavloc-localize mavloc-synth mavloc-build)
    if(TARGET ${program})
      add_dependencies(mavlink_link_test ${program})
    endif()
  endforeach()
  target_compile_definitions(mavlink_link_test PRIVATE MAVLOC_NODE_MODULES="${MAVLOC_NODE_DIR}/node_modules")
endif()
