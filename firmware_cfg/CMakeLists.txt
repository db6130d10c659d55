# Deployable settings (cameras, runtime profiles, service unit): data only.
# Installed beside the binaries.
install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/ DESTINATION share/mavloc/firmware_cfg
        PATTERN CMakeLists.txt EXCLUDE)
