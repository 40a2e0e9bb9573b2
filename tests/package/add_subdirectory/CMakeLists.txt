# Consumer that vendors sedloss with add_subdirectory and builds examples/minimal against it.
cmake_minimum_required(VERSION 3.16)
project(sedloss_add_subdirectory_consumer LANGUAGES CXX)
set(SEDLOSS_WITH_TORCH OFF CACHE BOOL "" FORCE)  # keep the check fast
add_subdirectory(${SEDLOSS_SOURCE_DIR} sedloss EXCLUDE_FROM_ALL)
add_subdirectory(${SEDLOSS_SOURCE_DIR}/examples/minimal minimal)
