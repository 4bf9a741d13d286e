# tsg_check_step(<value of TSG_STEP> <out-var>): the absolute path of a design-specialized step
# file (tsgyro-rt synth --step), or a configure error that names TSG_STEP and says what is wrong.
#
# A wrong file would otherwise build a libtsgyro_ctrl.a without tsg_step (the core leaves its
# generic step out under TSG_SPECIALIZED_STEP) and fail only at the firmware's link. The file must
# be a non-empty regular file, not one of the core's own sources, and define tsg_step() and
# tsg_specialized_params() (what synth --step writes). Relative paths are taken from
# CMAKE_SOURCE_DIR.
set(_tsg_step_hint "write it with tsgyro-rt synth DESIGN.toml --step FILE; an empty TSG_STEP is the generic step")
set(_tsg_step_max 16777216)  # 16 MiB; a step file is tens of kB
set(_tsg_core_dir "${CMAKE_CURRENT_LIST_DIR}/..")  # csrc/ (CMAKE_CURRENT_FUNCTION_LIST_DIR needs 3.17)

function(tsg_check_step value out)
  list(LENGTH value _n)
  if(_n GREATER 1)
    message(FATAL_ERROR "TSG_STEP: '${value}' is a list; give one step file (${_tsg_step_hint})")
  endif()
  get_filename_component(_path "${value}" ABSOLUTE BASE_DIR "${CMAKE_SOURCE_DIR}")
  if(NOT EXISTS "${_path}")
    message(FATAL_ERROR "TSG_STEP: ${value} does not exist (${_tsg_step_hint})")
  endif()
  if(IS_DIRECTORY "${_path}")
    message(FATAL_ERROR "TSG_STEP: ${value} is a folder, not a step file (${_tsg_step_hint})")
  endif()
  get_filename_component(_real "${_path}" REALPATH)
  foreach(_core tsg_ctrl.c tsg_fastmath.c)
    get_filename_component(_core_real "${_tsg_core_dir}/${_core}" REALPATH)
    get_filename_component(_name "${_real}" NAME)
    if(_real STREQUAL _core_real OR _name STREQUAL _core)
      message(FATAL_ERROR "TSG_STEP: ${value} is the core's ${_core}, which the library compiles anyway; "
        "TSG_STEP is the design-specialized step (${_tsg_step_hint})")
    endif()
  endforeach()
  file(SIZE "${_real}" _size)  # 0 for a character device or a pipe too
  if(_size EQUAL 0)
    message(FATAL_ERROR "TSG_STEP: ${value} is empty or not a regular file (${_tsg_step_hint})")
  endif()
  if(_size GREATER _tsg_step_max)
    message(FATAL_ERROR "TSG_STEP: ${value} has ${_size} bytes, more than a step file can have (${_tsg_step_max}); "
      "${_tsg_step_hint}")
  endif()
  file(READ "${_real}" _text LIMIT ${_tsg_step_max})
  # definitions, not prototypes or calls: the parameter list is followed by the body's brace
  set(_s "[ \t\r\n]*")
  set(_missing "")
  if(NOT _text MATCHES "tsg_status_t${_s}tsg_step${_s}\\([^;{)]*\\)${_s}{")
    list(APPEND _missing "tsg_step()")
  endif()
  if(NOT _text MATCHES "tsg_params_t${_s}\\*${_s}tsg_specialized_params${_s}\\(${_s}void${_s}\\)${_s}{")
    list(APPEND _missing "tsg_specialized_params()")
  endif()
  if(_missing)
    string(REPLACE ";" " and " _missing "${_missing}")
    message(FATAL_ERROR "TSG_STEP: ${value} does not define ${_missing}; it is not a design-specialized step "
      "file, and the library would have no tsg_step (${_tsg_step_hint})")
  endif()
  set(${out} "${_real}" PARENT_SCOPE)
endfunction()
