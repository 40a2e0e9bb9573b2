# A standalone consumer of sedloss: computes the SEDNet loss and its gradients from plain arrays.
#   cmake -S examples/minimal -B build-minimal -DCMAKE_PREFIX_PATH=<sedloss install prefix>
cmake_minimum_required(VERSION 3.16)
project(sedloss_minimal LANGUAGES CXX)

# Inside a parent project that did add_subdirectory(sedloss) the target already exists.
if(NOT TARGET sedloss::sedloss)
  find_package(sedloss CONFIG REQUIRED)
endif()

add_executable(sedloss_minimal main.cpp)
target_link_libraries(sedloss_minimal PRIVATE sedloss::sedloss)
