# The native Embree 3 baselines (embree, embreegrid, embreesubdiv): each folder's method.cmake
# includes this. They are built only where Embree 3 with its headers is installed
# (Debian/Ubuntu: apt-get install libembree-dev). Without it the three methods are registered
# as unavailable and say how to install it; everything else builds and runs. Their kernels
# include Embree's headers and call the library: the sanitizer build of the C++ unit tests
# (DISPBENCH_PYTHON=OFF) does not build them.
if(NOT DEFINED _dispbench_embree_checked)
  set(_dispbench_embree_checked TRUE)
  find_package(embree 3 QUIET)
  if(embree_FOUND)
    message(STATUS "dispbench: Embree ${embree_VERSION} found: building embree, embreegrid, embreesubdiv")
  else()
    message(STATUS "dispbench: Embree 3 not found: the methods embree, embreegrid and "
                   "embreesubdiv are not built (install: apt-get install libembree-dev)")
  endif()
endif()
if(embree_FOUND)
  # The shared device, refinement and binding headers live in methods/embree.
  list(APPEND DISPBENCH_METHOD_INCLUDE ${CMAKE_CURRENT_LIST_DIR})
  list(APPEND DISPBENCH_METHOD_LIBS embree)
else()
  set(DISPBENCH_METHOD_ENABLED OFF)
endif()
