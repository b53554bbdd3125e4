# cmake -DSRTC=<srtc binary> -DOUT=<file> -P srtc_completion.cmake: writes the bash completion
# script that the CLI prints (`srtc completion bash`), so the installed script matches the binary.
execute_process(COMMAND ${SRTC} completion bash OUTPUT_FILE ${OUT} RESULT_VARIABLE rc ERROR_VARIABLE err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "srtc completion bash failed (${rc}): ${err}")
endif()
