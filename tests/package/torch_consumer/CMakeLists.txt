# A consumer of the installed LibTorch adapter: find_package(sedloss COMPONENTS torch) pulls in
# LibTorch through the package config (Torch_DIR / CMAKE_PREFIX_PATH say where it is).
cmake_minimum_required(VERSION 3.16)
project(sedloss_torch_consumer LANGUAGES CXX)
find_package(sedloss CONFIG REQUIRED COMPONENTS torch)
add_executable(sedloss_torch_consumer main.cpp)
target_link_libraries(sedloss_torch_consumer PRIVATE sedloss::torch)
