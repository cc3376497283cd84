# Included after project() (CMAKE_PROJECT_INCLUDE) by scripts/build_interfaces.sh.
#
# The PyPI wheels of the ROS message packages export their Python binding targets
# (<pkg>__rosidl_generator_py) with the include directories of the machine that built the
# wheels (/opt/python/cp311-cp311/...). CMake refuses an imported target whose include
# directory does not exist, so once every find_package() has run (a deferred call at the end
# of the directory), point those targets at this interpreter's Python and NumPy headers.
cmake_minimum_required(VERSION 3.19)
if(NOT MC_PYTHON_INCLUDE OR NOT MC_NUMPY_INCLUDE)
  message(FATAL_ERROR "python_fixup.cmake needs -DMC_PYTHON_INCLUDE=... and -DMC_NUMPY_INCLUDE=...")
endif()

function(mc_fix_python_binding_targets)
  get_property(targets DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  foreach(target IN LISTS targets)
    if(target MATCHES "__rosidl_generator_py$")
      get_target_property(dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
      if(dirs)
        set(fixed "")
        foreach(dir IN LISTS dirs)
          if(dir MATCHES "numpy")
            list(APPEND fixed "${MC_NUMPY_INCLUDE}")
          elseif(dir MATCHES "include/python3")
            list(APPEND fixed "${MC_PYTHON_INCLUDE}")
          elseif(EXISTS "${dir}")
            list(APPEND fixed "${dir}")
          endif()
        endforeach()
        list(REMOVE_DUPLICATES fixed)
        set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${fixed}")
      endif()
    endif()
  endforeach()
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL mc_fix_python_binding_targets)
