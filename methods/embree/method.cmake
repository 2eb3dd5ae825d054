# Native Embree 3: built only where it is installed (../embree/embree.cmake).
include(${CMAKE_CURRENT_LIST_DIR}/../embree/embree.cmake)
