# Fails when a file of folder LAYER includes a learners header from a folder not in ALLOWED
# (the folder itself and the layers below it): includes run only downward.
foreach(f ${FILES})
  file(STRINGS ${f} lines REGEX "^#include \"[a-z_]+/")
  foreach(line ${lines})
    string(REGEX REPLACE "^#include \"([a-z_]+)/.*" "\\1" folder "${line}")
    list(FIND ALLOWED ${folder} at)
    if(at EQUAL -1)
      string(REPLACE ";" ", " below "${ALLOWED}")
      message(FATAL_ERROR "${f}: ${line} runs up or sideways: ${LAYER}/ may include only from ${below}")
    endif()
  endforeach()
endforeach()
file(WRITE ${STAMP} "")
