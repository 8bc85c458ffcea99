cmake_minimum_required(VERSION 3.16)
project(latte_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(visualization_msgs REQUIRED)
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)

rosidl_generate_interfaces(${PROJECT_NAME}
  "srv/ClickToBox.srv"
  DEPENDENCIES geometry_msgs sensor_msgs visualization_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

# The pip wheels export a rosidl_generator_py include dir that does not exist in the
# venv; point the imported targets at the real Python and NumPy headers instead.
foreach(dep builtin_interfaces std_msgs geometry_msgs sensor_msgs visualization_msgs
            service_msgs type_description_interfaces)
  if(TARGET ${dep}::${dep}__rosidl_generator_py)
    set_target_properties(${dep}::${dep}__rosidl_generator_py PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endforeach()
