cmake_minimum_required(VERSION 3.16)
project(walker_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

# Work-around for the pip "ros-*" wheels: some of their exported CMake targets
# carry include directories of the image the wheels were built in (for example
# /opt/python/cp311-cp311/include/python3.11). CMake refuses imported targets
# whose INTERFACE_INCLUDE_DIRECTORIES do not exist, so drop the non-existent
# entries. On a normal ROS 2 install every path exists and nothing changes.
# Generator expressions are kept untouched.
function(walker_msgs_drop_missing_include_dirs)
  if(CMAKE_VERSION VERSION_LESS 3.21)  # no IMPORTED_TARGETS directory property
    return()
  endif()
  get_property(_targets DIRECTORY PROPERTY IMPORTED_TARGETS)
  foreach(_tgt IN LISTS _targets)
    get_target_property(_dirs ${_tgt} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_kept "")
    set(_changed FALSE)
    foreach(_d IN LISTS _dirs)
      if(_d MATCHES "^\\$<" OR EXISTS "${_d}")
        list(APPEND _kept "${_d}")
      else()
        set(_changed TRUE)
      endif()
    endforeach()
    if(_changed)
      message(STATUS "walker_msgs: dropping non-existent include dirs of imported target ${_tgt}")
      set_target_properties(${_tgt} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
    endif()
  endforeach()
endfunction()

set(walker_msgs_INTERFACES
  "msg/GaitStep.msg"
  "msg/GaitSummary.msg"
  "msg/Inclination.msg"
  "msg/ModelState.msg"
  "msg/TrialEvent.msg"
  "srv/ResetSimulation.srv"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${walker_msgs_INTERFACES}
  DEPENDENCIES builtin_interfaces std_msgs
)

# rosidl_generate_interfaces() finds Python and the typesupport packages, which
# import more targets; filter after it (the check happens at generate time).
walker_msgs_drop_missing_include_dirs()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
