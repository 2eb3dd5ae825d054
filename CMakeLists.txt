cmake_minimum_required(VERSION 3.18)
project(dispbench LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.10 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(nanobind CONFIG REQUIRED)
find_package(Threads REQUIRED)

# One extension per method folder, all built from the header-only core in methods/core.
# -O2 with neither -ffast-math nor FMA contraction: shared edges must be decided from
# bitwise-identical numbers on both sides, so every expression is evaluated as written.
function(dispbench_module name dest)
  nanobind_add_module(${name} NB_STATIC ${ARGN})
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/methods/core/include)
  target_link_libraries(${name} PRIVATE Threads::Threads)
  target_compile_options(${name} PRIVATE -O2 -ffp-contract=off -Wall -Wextra)
  install(TARGETS ${name} LIBRARY DESTINATION ${dest})
endfunction()

dispbench_module(_displacement dispbench/datasets datasets/displacement_bind.cpp)
dispbench_module(_direct dispbench/methods/direct methods/direct/bind.cpp)
dispbench_module(_pretess dispbench/methods/pretess methods/pretess/bind.cpp)
dispbench_module(_march dispbench/methods/march methods/march/bind.cpp)
dispbench_module(_cache dispbench/methods/cache methods/cache/bind.cpp)
