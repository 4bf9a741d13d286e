# csrc/CMakeLists.txt: the firmware core of tsgyro-rt as the library tsgyro_ctrl (alias tsgyro::ctrl).
#
#   add_subdirectory(tsgyro-rt/csrc)               # or find_package(tsgyro) after an install
#   target_link_libraries(app PRIVATE tsgyro::ctrl)
#
# Options (cache variables):
#   TSG_USE_FLOAT   float core (-DTSG_USE_FLOAT; the right choice on a single-precision FPU)
#   TSG_FAST_POW    fast float powers of tsg_fastmath.c (-DTSG_FAST_POW)
#   TSG_STEP        a design-specialized step file (tsgyro-rt synth --step), compiled in with
#                   -DTSG_SPECIALIZED_STEP in place of the generic tsg_step (checked by
#                   cmake/tsg_check_step.cmake: a file that defines tsg_step, not the core's)
#   TSG_HEADER_DIR  folder of the gains header (tsgyro-rt synth --header), added to the include path
#   TSG_INSTALL     install rules and package config (default ON when csrc/ is the top-level project)
# (relative paths are taken from the top-level source folder, CMAKE_SOURCE_DIR; on the command
# line CMake makes them absolute against the current folder, as for any FILEPATH/PATH entry)
# Only the firmware core (the .c files at the top of csrc/) goes in; csrc/host is host code.
# Cross build for a Cortex-M4F: -DCMAKE_TOOLCHAIN_FILE=<absolute path of csrc/cmake/arm-none-eabi.cmake>.
cmake_minimum_required(VERSION 3.16...3.31)
project(tsgyro VERSION 0.1.0 LANGUAGES C)

option(TSG_USE_FLOAT "Float core (-DTSG_USE_FLOAT)" OFF)
option(TSG_FAST_POW "Fast float powers (-DTSG_FAST_POW)" OFF)
set(TSG_STEP "" CACHE FILEPATH "Design-specialized step file (tsgyro-rt synth --step); empty: the generic step")
set(TSG_HEADER_DIR "" CACHE PATH "Folder of the gains header (tsgyro-rt synth --header)")
option(TSG_WERROR "Treat the core's warnings as errors (the project's own builds do)" OFF)
if(CMAKE_SOURCE_DIR STREQUAL CMAKE_CURRENT_SOURCE_DIR)
  set(_tsg_top ON)
else()
  set(_tsg_top OFF)
endif()
option(TSG_INSTALL "Install rules and the package config (default: on when csrc/ is the top-level project)" ${_tsg_top})

include(GNUInstallDirs)

add_library(tsgyro_ctrl STATIC tsg_ctrl.c tsg_fastmath.c)
add_library(tsgyro::ctrl ALIAS tsgyro_ctrl)
set_target_properties(tsgyro_ctrl PROPERTIES
  C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF   # -std=c99, not gnu99
  EXPORT_NAME ctrl OUTPUT_NAME tsgyro_ctrl)

set(_tsg_headers tsg_ctrl.h tsg_math.h tsg_checks.h tsg_fastmath.h)
target_include_directories(tsgyro_ctrl PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/tsgyro>)
# Without contraction: fused multiply-adds change the rounding (bit identity of the double
# build, the golden vectors) and the instruction mix the cycle figures are for. PUBLIC, so
# that the application's translation units that include the header get it too.
target_compile_options(tsgyro_ctrl PUBLIC $<$<C_COMPILER_ID:GNU,Clang,AppleClang>:-ffp-contract=off>)
if(TSG_USE_FLOAT)
  target_compile_definitions(tsgyro_ctrl PUBLIC TSG_USE_FLOAT)   # the type tsg_real_t is part of the API
endif()
if(TSG_FAST_POW)
  target_compile_definitions(tsgyro_ctrl PRIVATE TSG_FAST_POW)
endif()
# Not if(TSG_STEP): a value such as OFF, 0 or find_file's TSG_STEP-NOTFOUND would quietly mean
# the generic step.
if(NOT TSG_STEP STREQUAL "")
  include("${CMAKE_CURRENT_SOURCE_DIR}/cmake/tsg_check_step.cmake")
  tsg_check_step("${TSG_STEP}" _tsg_step)
  target_sources(tsgyro_ctrl PRIVATE "${_tsg_step}")
  target_compile_definitions(tsgyro_ctrl PRIVATE TSG_SPECIALIZED_STEP)
endif()
if(NOT TSG_HEADER_DIR STREQUAL "")
  get_filename_component(_tsg_hdir "${TSG_HEADER_DIR}" ABSOLUTE BASE_DIR "${CMAKE_SOURCE_DIR}")
  if(NOT IS_DIRECTORY "${_tsg_hdir}")
    message(FATAL_ERROR "TSG_HEADER_DIR: ${TSG_HEADER_DIR} is not a folder")
  endif()
  target_include_directories(tsgyro_ctrl PUBLIC $<BUILD_INTERFACE:${_tsg_hdir}>)
endif()
if(CMAKE_C_COMPILER_ID MATCHES "GNU|Clang")
  # the project's strict warning set, for the core's own sources only
  target_compile_options(tsgyro_ctrl PRIVATE -pedantic -Wall -Wextra -Wconversion -Wdouble-promotion -Wshadow
    -Wstrict-prototypes $<$<BOOL:${TSG_WERROR}>:-Werror>)
  if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
    target_compile_options(tsgyro_ctrl PRIVATE -O2)   # no build type: the -O2 of csrc/Makefile and of the figures
  endif()
endif()
if(NOT MSVC)
  target_link_libraries(tsgyro_ctrl PUBLIC m)   # libm (newlib's on arm-none-eabi)
endif()

# Install: the library, the public headers (and the gains headers of TSG_HEADER_DIR), and a
# package config for find_package(tsgyro) that exports tsgyro::ctrl.
if(TSG_INSTALL)
  include(CMakePackageConfigHelpers)
  install(TARGETS tsgyro_ctrl EXPORT tsgyroTargets
    ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
    INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/tsgyro)
  install(FILES ${_tsg_headers} DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/tsgyro)
  if(NOT TSG_HEADER_DIR STREQUAL "")
    install(DIRECTORY "${_tsg_hdir}/" DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/tsgyro FILES_MATCHING PATTERN "*.h")
  endif()
  install(EXPORT tsgyroTargets NAMESPACE tsgyro:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/tsgyro)
  file(WRITE "${CMAKE_CURRENT_BINARY_DIR}/tsgyroConfig.cmake.in"
    "@PACKAGE_INIT@\ninclude(\"\${CMAKE_CURRENT_LIST_DIR}/tsgyroTargets.cmake\")\ncheck_required_components(tsgyro)\n")
  configure_package_config_file("${CMAKE_CURRENT_BINARY_DIR}/tsgyroConfig.cmake.in"
    "${CMAKE_CURRENT_BINARY_DIR}/tsgyroConfig.cmake" INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/tsgyro)
  write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/tsgyroConfigVersion.cmake"
    VERSION ${PROJECT_VERSION} COMPATIBILITY SameMajorVersion)
  install(FILES "${CMAKE_CURRENT_BINARY_DIR}/tsgyroConfig.cmake" "${CMAKE_CURRENT_BINARY_DIR}/tsgyroConfigVersion.cmake"
    DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/tsgyro)
endif()
