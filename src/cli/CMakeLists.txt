# sedloss_cli: what the programs (sedloss-eval, the sednet trainer) share and the library does not
# ship: the terminal progress bar and the memory settings. Header-only, standard library only; not installed.
add_library(sedloss_cli INTERFACE)
add_library(sedloss::cli ALIAS sedloss_cli)
target_include_directories(sedloss_cli INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_compile_features(sedloss_cli INTERFACE cxx_std_17)
