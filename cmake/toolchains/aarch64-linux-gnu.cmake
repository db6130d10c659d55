# Cross compiling for 64-bit ARM Linux (aarch64: the companion computers,
# Raspberry Pi 4/5, Jetson Orin, VOXL 2) on Debian with crossbuild-essential-arm64
# and the :arm64 packages of the runtime's dependencies installed beside the
# native ones (multiarch). tools/cross-arm64.sh installs them and uses this file:
#   cmake -S . -B build-arm64 -DCMAKE_TOOLCHAIN_FILE=cmake/toolchains/aarch64-linux-gnu.cmake -DMAVLOC_RUNTIME_ONLY=ON
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)
# Debian multiarch: arm64 libraries, CMake packages and pkg-config files lie
# in /usr/lib/aarch64-linux-gnu next to the native ones, headers in /usr/include.
set(CMAKE_LIBRARY_ARCHITECTURE aarch64-linux-gnu)
set(ENV{PKG_CONFIG_LIBDIR} /usr/lib/aarch64-linux-gnu/pkgconfig:/usr/share/pkgconfig)
set(ENV{PKG_CONFIG_PATH} "")
# Programs the build runs (flatc) are the build machine's (no find root
# path). The built test programs run under qemu user emulation
# (qemu-user-static), which ctest and gtest_discover_tests put in front of
# every command of a built target. Without -L: the programs' loader
# (/lib/ld-linux-aarch64.so.1) and libc are those of libc6:arm64, the
# version the :arm64 libraries were built against; with the cross
# toolchain's older copy (-L /usr/aarch64-linux-gnu) cv::GaussianBlur
# never returned under qemu.
find_program(MAVLOC_QEMU_AARCH64 qemu-aarch64-static)
if(MAVLOC_QEMU_AARCH64)
  set(CMAKE_CROSSCOMPILING_EMULATOR ${MAVLOC_QEMU_AARCH64})
endif()
