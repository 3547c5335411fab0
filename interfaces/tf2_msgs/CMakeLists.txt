cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(rosidl_default_generators REQUIRED)

# The PyPI wheels' exported Python targets name the include paths of the machine that built them
# (/opt/python/...): point them at this interpreter's headers and numpy's before anything links them.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
foreach(_dep builtin_interfaces std_msgs geometry_msgs)
  if(TARGET ${_dep}::${_dep}__rosidl_generator_py)
    set_target_properties(${_dep}::${_dep}__rosidl_generator_py PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TF2Error.msg"
  "msg/TFMessage.msg"
  DEPENDENCIES builtin_interfaces geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
