# ctest: the installed package with the LibTorch adapter is relocatable. Configures a copy of
# sedloss with the adapter (no tests, tools or examples), installs it into WORK/first, copies
# that tree to WORK/moved, removes the original and builds and runs a consumer of
# sedloss::torch against the copy.
#   cmake -DSOURCE=... -DWORK=... -DGENERATOR=... -DCXX=... -DTORCH_DIR=... [-DLAUNCHER=...]
#         -P relocate_torch.cmake
file(REMOVE_RECURSE "${WORK}")
set(first "${WORK}/first")
set(moved "${WORK}/moved")

function(run step)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "relocate_torch: ${step} failed (${rc})")
  endif()
endfunction()

set(common -G "${GENERATOR}" -DCMAKE_CXX_COMPILER=${CXX} -DCMAKE_BUILD_TYPE=Release
    "-DTorch_DIR=${TORCH_DIR}")
if(LAUNCHER)
  list(APPEND common -DCMAKE_CXX_COMPILER_LAUNCHER=${LAUNCHER})
endif()
run(configure ${CMAKE_COMMAND} -S "${SOURCE}" -B "${WORK}/build" ${common}
    -DSEDLOSS_BUILD_TESTS=OFF -DSEDLOSS_BUILD_BENCH=OFF -DSEDLOSS_BUILD_TOOLS=OFF
    -DSEDLOSS_BUILD_EXAMPLES=OFF -DSEDLOSS_BUILD_PYTHON=OFF -DSEDLOSS_WITH_TORCH=ON)
run(build ${CMAKE_COMMAND} --build "${WORK}/build" --parallel 2)
run(install ${CMAKE_COMMAND} --install "${WORK}/build" --prefix "${first}")

# The exported files name neither the first prefix nor any library by absolute path.
file(GLOB_RECURSE exported "${first}/*.cmake")
foreach(file IN LISTS exported)
  file(READ "${file}" text)
  string(FIND "${text}" "${first}" at)
  if(NOT at EQUAL -1)
    message(FATAL_ERROR "relocate_torch: ${file} names the install prefix ${first}")
  endif()
  if(text MATCHES "[\"; ](/[^\"; ]*\\.(so|a)(\\.[0-9]+)*)[\"; ]")
    message(FATAL_ERROR "relocate_torch: ${file} links ${CMAKE_MATCH_1} by absolute path")
  endif()
endforeach()
if(NOT EXISTS "${first}/lib/cmake/sedloss/sedlossTorchTargets.cmake"
   AND NOT EXISTS "${first}/lib64/cmake/sedloss/sedlossTorchTargets.cmake")
  file(GLOB_RECURSE found "${first}/*sedlossTorchTargets.cmake")
  if(NOT found)
    message(FATAL_ERROR "relocate_torch: no sedlossTorchTargets.cmake under ${first}")
  endif()
endif()

file(COPY "${first}/" DESTINATION "${moved}")
file(REMOVE_RECURSE "${first}" "${WORK}/build")
run(consumer-configure ${CMAKE_COMMAND} -S "${CMAKE_CURRENT_LIST_DIR}/torch_consumer"
    -B "${WORK}/consumer" ${common} "-DCMAKE_PREFIX_PATH=${moved}")
run(consumer-build ${CMAKE_COMMAND} --build "${WORK}/consumer" --parallel 2)
run(consumer-run "${WORK}/consumer/sedloss_torch_consumer")
