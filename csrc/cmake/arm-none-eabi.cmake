# Toolchain file for a Cortex-M4F (arm-none-eabi-gcc, FPv4-SP, hard float ABI), the flags of
# `make -C csrc PLATFORM=cortex-m4f`:
#   cmake -S csrc -B build/m4f -DCMAKE_TOOLCHAIN_FILE="$PWD/csrc/cmake/arm-none-eabi.cmake" \
#         -DTSG_USE_FLOAT=ON -DTSG_FAST_POW=ON -DTSG_HEADER_DIR="$PWD/gains"
# (an absolute path: CMake looks a relative one up in the build and the source folder, not in
# the current one)
# TSG_CROSS overrides the tool prefix (default arm-none-eabi-).
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)
if(NOT DEFINED TSG_CROSS)
  set(TSG_CROSS arm-none-eabi-)
endif()
set(CMAKE_C_COMPILER ${TSG_CROSS}gcc)
set(CMAKE_AR ${TSG_CROSS}ar CACHE FILEPATH "archiver")
set(CMAKE_RANLIB ${TSG_CROSS}ranlib CACHE FILEPATH "ranlib")
# The compiler check links a program: a static library is enough (no startup files, no board).
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)
set(CMAKE_C_FLAGS_INIT "-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -ffunction-sections -fdata-sections")
set(CMAKE_EXE_LINKER_FLAGS_INIT "--specs=nosys.specs -Wl,--gc-sections")
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)
