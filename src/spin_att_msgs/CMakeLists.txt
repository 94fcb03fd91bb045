cmake_minimum_required(VERSION 3.16)
project(spin_att_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

# The ROS 2 wheels on PyPI export *__rosidl_generator_py targets whose include
# directories point into the image they were built in (/opt/python/...). Drop
# entries that do not exist here; on a normal ROS install nothing is removed.
foreach(_dep builtin_interfaces std_msgs geometry_msgs service_msgs)
  set(_tgt "${_dep}::${_dep}__rosidl_generator_py")
  if(TARGET ${_tgt})
    get_target_property(_dirs ${_tgt} INTERFACE_INCLUDE_DIRECTORIES)
    if(_dirs)
      set(_kept "")
      foreach(_d ${_dirs})
        if(EXISTS "${_d}" OR _d MATCHES "^\\$<")
          list(APPEND _kept "${_d}")
        endif()
      endforeach()
      set_target_properties(${_tgt} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
    endif()
  endif()
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/RfBurst.msg"
  "msg/GpsEphemeris.msg"
  "msg/ReceiverState.msg"
  "msg/HorizonCrossing.msg"
  "msg/SatTrack.msg"
  "msg/DiffPhase.msg"
  "msg/AttitudeBatch.msg"
  "msg/SmoothedSolution.msg"
  "msg/EndOfStream.msg"
  "msg/LogTimes.msg"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
