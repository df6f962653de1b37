cmake_minimum_required(VERSION 3.22)
project(biro_interfaces)

# Built with plain CMake into the project's venv (ROS 2 Jazzy from pip wheels, no system ROS):
#   cmake -S src/biro_interfaces -B build/biro_interfaces -DCMAKE_PREFIX_PATH=$VENV
#         -DCMAKE_INSTALL_PREFIX=$VENV -DPython3_EXECUTABLE=$VENV/bin/python -DBUILD_TESTING=OFF
# (scripts/build_interfaces.sh does exactly this).

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

# The pip wheels were built in a manylinux container: their exported *__rosidl_generator_py
# targets name include directories under /opt/python/cp3XX-cp3XX/... that do not exist here, and
# CMake refuses to generate. Point them at this interpreter's Python and NumPy headers instead.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
function(biro_fix_manylinux_includes)
  foreach(pkg IN ITEMS ${ARGN})
    foreach(kind IN ITEMS py c)
      set(tgt "${pkg}::${pkg}__rosidl_generator_${kind}")
      if(TARGET ${tgt})
        get_target_property(dirs ${tgt} INTERFACE_INCLUDE_DIRECTORIES)
        if(dirs)
          set(fixed "")
          set(changed FALSE)
          foreach(d IN LISTS dirs)
            if(d MATCHES "^/opt/python/")
              set(changed TRUE)
            else()
              list(APPEND fixed "${d}")
            endif()
          endforeach()
          if(changed)
            list(APPEND fixed ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
            list(REMOVE_DUPLICATES fixed)
            set_target_properties(${tgt} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${fixed}")
          endif()
        endif()
      endif()
    endforeach()
  endforeach()
endfunction()
biro_fix_manylinux_includes(std_msgs builtin_interfaces)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/MotorState.msg"
  "msg/GnssStatus.msg"
  "msg/RentalInfo.msg"
  "msg/ElevationEstimate.msg"
  "msg/EnergyEstimate.msg"
  "msg/EffectEnergy.msg"
  "msg/Advice.msg"
  "msg/Range.msg"
  DEPENDENCIES std_msgs builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
