# sedloss_evaluation: the offline evaluation of disparity + uncertainty maps (metrics over images,
# table / JSON / CSV reports, gnuplot plots, colour-mapped images). sedloss-eval (tools/) is a
# command line over it; the sednet trainer evaluates its test sets with it. Needs sedloss::io
# (libpng) and nlohmann-json (private); gnuplot is found at configure time and run when present.
find_package(nlohmann_json 3 CONFIG QUIET)
if(NOT TARGET sedloss::io OR NOT nlohmann_json_FOUND)
  message(STATUS "sedloss_evaluation: needs libpng (sedloss::io) and nlohmann-json; not built")
  return()
endif()
find_program(SEDLOSS_GNUPLOT gnuplot)

add_library(sedloss_evaluation STATIC evaluation.cpp offline_report.cpp plots.cpp)
add_library(sedloss::evaluation ALIAS sedloss_evaluation)
target_include_directories(sedloss_evaluation PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(sedloss_evaluation PUBLIC sedloss::io sedloss::sedloss
                                         PRIVATE nlohmann_json::nlohmann_json)
target_compile_features(sedloss_evaluation PUBLIC cxx_std_17)
if(SEDLOSS_GNUPLOT)
  target_compile_definitions(sedloss_evaluation PRIVATE
                             SEDLOSS_GNUPLOT_EXECUTABLE="${SEDLOSS_GNUPLOT}")
endif()
sedloss_warnings(sedloss_evaluation)
sedloss_add_sanitizers(sedloss_evaluation)
