cmake_minimum_required(VERSION 3.18)
project(dispbench LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

# DISPBENCH_PYTHON=OFF builds no extension (no Python or nanobind needed): with
# DISPBENCH_CPP_TESTS=ON that is the sanitizer build of the C++ unit tests (.ci/run).
option(DISPBENCH_PYTHON "build the Python extensions" ON)
option(DISPBENCH_CPP_TESTS "build the C++ unit tests (ctest)" OFF)
find_package(Threads REQUIRED)

# Two header-only C++ floors, included downward only: datasets/core (vectors, meshes, the
# displacement evaluators, the level-N grid, scene arrays and their checks: what a scene is)
# and methods/core, the kit every method shares (rays, shells, BVHs, the tracer binding; it
# includes the data floor). A method's own kernel headers sit in its folder beside bind.cpp
# (methods/<m>/), on the include path of that method's module alone. Each floor's binding
# helpers sit beside it in core/src; the data floor's extension gets the data floor's
# directories alone, so an include of a method header there fails to compile.
set(DISPBENCH_DATA_INCLUDE ${CMAKE_CURRENT_SOURCE_DIR}/datasets/core/include)
set(DISPBENCH_METHODS_INCLUDE ${CMAKE_CURRENT_SOURCE_DIR}/methods/core/include)
set(DISPBENCH_DATA_BIND ${CMAKE_CURRENT_SOURCE_DIR}/datasets/core/src)
set(DISPBENCH_METHODS_BIND ${CMAKE_CURRENT_SOURCE_DIR}/methods/core/src)

if(DISPBENCH_CPP_TESTS)
  enable_testing()
  add_executable(dispbench_core_tests tests/cpp/test_core.cpp)
  # The kernels it tests by name, from their method folders.
  target_include_directories(dispbench_core_tests PRIVATE ${DISPBENCH_DATA_INCLUDE} ${DISPBENCH_METHODS_INCLUDE}
                             ${CMAKE_CURRENT_SOURCE_DIR}/methods/direct ${CMAKE_CURRENT_SOURCE_DIR}/methods/march
                             ${CMAKE_CURRENT_SOURCE_DIR}/methods/cache ${CMAKE_CURRENT_SOURCE_DIR}/methods/hier)
  target_link_libraries(dispbench_core_tests PRIVATE Threads::Threads)
  target_compile_options(dispbench_core_tests PRIVATE -O1 -g -ffp-contract=off -Wall -Wextra)
  add_test(NAME core COMMAND dispbench_core_tests)
endif()

if(NOT DISPBENCH_PYTHON)
  return()
endif()
find_package(Python 3.10 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(nanobind CONFIG REQUIRED)

# One extension per method folder and one for the data floor, built from the header-only
# cores in datasets/core and methods/core. The scene's SceneData type is bound once, in the
# data floor's _displacement, and accepted by every method's extension: nanobind shares type
# bindings across extensions built with the same nanobind ABI, compiler and NB_DOMAIN
# (NB_STATIC or not; tests/test_bindings.py checks it); the domain keeps them apart from other
# projects' nanobind extensions in the same process.
# -O2 with neither -ffast-math nor FMA contraction: shared edges must be decided from
# bitwise-identical numbers on both sides, so every expression is evaluated as written.
set(DISPBENCH_CXX_OPTIONS -O2 -ffp-contract=off -Wall -Wextra)
# The compiler and its flags, compiled in so that every results row can record them.
string(TOUPPER "${CMAKE_BUILD_TYPE}" _build_type)
string(JOIN " " DISPBENCH_FLAGS_TEXT ${CMAKE_CXX_FLAGS} ${CMAKE_CXX_FLAGS_${_build_type}}
       ${DISPBENCH_CXX_OPTIONS})
# dispbench_module(name dest floor sources...): floor DATA sees the data floor alone, METHODS
# both floors.
function(dispbench_module name dest floor)
  nanobind_add_module(${name} NB_STATIC NB_DOMAIN dispbench ${ARGN})
  target_include_directories(${name} PRIVATE ${DISPBENCH_DATA_INCLUDE} ${DISPBENCH_DATA_BIND})
  if(floor STREQUAL "METHODS")
    target_include_directories(${name} PRIVATE ${DISPBENCH_METHODS_INCLUDE} ${DISPBENCH_METHODS_BIND})
  endif()
  target_link_libraries(${name} PRIVATE Threads::Threads)
  target_compile_options(${name} PRIVATE ${DISPBENCH_CXX_OPTIONS})
  target_compile_definitions(${name} PRIVATE
    "DISPBENCH_CXX_COMPILER=\"${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION}\""
    "DISPBENCH_CXX_FLAGS=\"${DISPBENCH_FLAGS_TEXT}\"")
  install(TARGETS ${name} LIBRARY DESTINATION ${dest})
endfunction()

dispbench_module(_displacement dispbench/datasets DATA datasets/displacement_bind.cpp)

# Every method folder with a bind.cpp is one extension, methods/<m>/bind.cpp -> module _<m>,
# installed as dispbench.methods.<m>._<m>; no line here names a method. A folder may hold a
# method.cmake, included just before its module is made, that sets:
#   DISPBENCH_METHOD_ENABLED  OFF to skip the module (e.g. a system library is missing);
#   DISPBENCH_METHOD_INCLUDE  extra include directories;
#   DISPBENCH_METHOD_LIBS     extra libraries to link;
#   DISPBENCH_METHOD_OPTIONS  extra compile options.
# (the method's name is in DISPBENCH_METHOD, its folder in DISPBENCH_METHOD_DIR). CONFIGURE_DEPENDS
# re-runs the glob at build time, so a new folder is picked up without a fresh configure.
file(GLOB _dispbench_binds CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/methods/*/bind.cpp)
foreach(_bind IN LISTS _dispbench_binds)
  get_filename_component(DISPBENCH_METHOD_DIR ${_bind} DIRECTORY)
  get_filename_component(DISPBENCH_METHOD ${DISPBENCH_METHOD_DIR} NAME)
  set(DISPBENCH_METHOD_ENABLED ON)
  set(DISPBENCH_METHOD_INCLUDE "")
  set(DISPBENCH_METHOD_LIBS "")
  set(DISPBENCH_METHOD_OPTIONS "")
  if(EXISTS ${DISPBENCH_METHOD_DIR}/method.cmake)
    include(${DISPBENCH_METHOD_DIR}/method.cmake)
  endif()
  if(NOT DISPBENCH_METHOD_ENABLED)
    continue()
  endif()
  set(_target _${DISPBENCH_METHOD})
  dispbench_module(${_target} dispbench/methods/${DISPBENCH_METHOD} METHODS ${_bind})
  target_include_directories(${_target} PRIVATE ${DISPBENCH_METHOD_DIR} ${DISPBENCH_METHOD_INCLUDE})
  target_link_libraries(${_target} PRIVATE ${DISPBENCH_METHOD_LIBS})
  target_compile_options(${_target} PRIVATE ${DISPBENCH_METHOD_OPTIONS})
endforeach()
