# Repair the include paths that the ROS 2 wheels on PyPI hard-code into their CMake exports.
#
# The wheels are built in a manylinux container, and the `<pkg>__rosidl_generator_py` targets
# they export (builtin_interfaces, std_msgs, ...) name that container's Python and numpy headers
# (/opt/python/cp3XX-cp3XX/include/python3.X, .../numpy/_core/include). Those paths do not exist
# here, and CMake refuses an imported target whose include directory is missing.
#
# cnmpc_fleet.ros.build_msgs passes this file as CMAKE_PROJECT_INCLUDE, so the package's own
# CMakeLists.txt stays the plain ROS one (colcon on a ROS install builds it unchanged). It defers
# one call to the end of the top-level CMakeLists.txt, when every imported target exists, and
# rewrites each missing include directory of an imported target: a Python header directory
# becomes this build's Python3_INCLUDE_DIRS, a numpy one Python3_NumPy_INCLUDE_DIRS (both found
# by rosidl_generator_py's find_package(Python3 ... NumPy)), and any other missing one is dropped
# with a message. Existing paths are left alone, so it is a no-op with wheels that get fixed.

function(cnmpc_fleet_repair_wheel_include_paths)
  get_directory_property(targets DIRECTORY "${CMAKE_SOURCE_DIR}" IMPORTED_TARGETS)
  foreach(target IN LISTS targets)
    get_target_property(dirs "${target}" INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT dirs)
      continue()
    endif()
    set(repaired "")
    set(changed FALSE)
    foreach(dir IN LISTS dirs)
      if(dir MATCHES "^\\$<" OR EXISTS "${dir}")
        list(APPEND repaired "${dir}")
        continue()
      endif()
      set(changed TRUE)
      if(dir MATCHES "/numpy/(_core/)?include$")
        list(APPEND repaired ${Python3_NumPy_INCLUDE_DIRS})
      elseif(dir MATCHES "/include/python3\\.[0-9]+$")
        list(APPEND repaired ${Python3_INCLUDE_DIRS})
      else()
        message(STATUS "cnmpc_fleet: dropping missing include path ${dir} of ${target}")
      endif()
    endforeach()
    if(changed)
      list(REMOVE_DUPLICATES repaired)
      set_target_properties("${target}" PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${repaired}")
      message(STATUS "cnmpc_fleet: ${target} includes ${repaired}")
    endif()
  endforeach()
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL cnmpc_fleet_repair_wheel_include_paths)
