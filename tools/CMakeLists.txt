# sedloss-eval: the command line over the evaluation library (src/evaluation, sedloss::evaluation).
# Built when that library (libpng, nlohmann-json) and CLI11 are found.
if(NOT TARGET sedloss::evaluation)
  message(STATUS "sedloss-eval: needs sedloss::evaluation (libpng, nlohmann-json); not built")
  return()
endif()
find_package(CLI11 CONFIG QUIET)
if(NOT CLI11_FOUND)
  message(STATUS "sedloss-eval: CLI11 not found (Debian: libcli11-dev); not built")
  return()
endif()

add_executable(sedloss-eval sedloss_eval/main.cpp)
target_link_libraries(sedloss-eval PRIVATE sedloss::evaluation sedloss::cli CLI11::CLI11)
sedloss_warnings(sedloss-eval)
sedloss_add_sanitizers(sedloss-eval)
install(TARGETS sedloss-eval RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
