# The example firmware for QEMU's mps2-an386 board (Cortex-M4F) around a rollgen-generated hand,
# which it consumes as a firmware project would: add_subdirectory() of the folder that
# `rollgen generate SPEC --real float` writes (NAME.h, NAME.c and its CMakeLists.txt: the static
# library target NAME).
#
#   cmake -S examples/firmware -B build/fw -DCMAKE_TOOLCHAIN_FILE=$PWD/examples/firmware/arm-none-eabi.cmake \
#         -DHAND=NAME -DHAND_DIR=path/to/NAME -DSAMPLES_DIR=folder/of/samples.h
#   cmake --build build/fw
#
# Executables (build/fw/*.elf, with a .map each):
#   NAME_firmware -> NAME.elf          main.c: the generated code on the recorded samples, in a for loop
#   NAME_loop     -> NAME_loop.elf     loop_main.c: the 1 kHz control loop in SysTick's interrupt (only
#                                      when the hand has NAME_estimate and samples.h is a recorded loop)
#   NAME_entries  -> NAME_entries.elf  main.c linked with every NAME_* entry point kept (the static stack
#                                      analysis of rollgen firmware reads it)
# samples.h is written by `rollgen firmware` (DIR/src/samples.h; DIR/src is this folder with the
# hand and the samples beside it, so `cmake -S DIR/src -B ... -DHAND=NAME` needs nothing else).
cmake_minimum_required(VERSION 3.13)
project(rollgen_firmware C)

set(HAND "" CACHE STRING "the hand's name: the generated library target and NAME.h")
set(HAND_DIR "" CACHE PATH "the hand's generated folder (NAME.h, NAME.c, CMakeLists.txt); default ./NAME")
set(SAMPLES_DIR "" CACHE PATH "the folder of samples.h (written by rollgen firmware); default this folder")
option(RG_STRICT "compile every object, the generated ones too, with -Wall -Wextra -Wpedantic -Wfloat-equal -Werror" ON)

if(NOT HAND)
  message(FATAL_ERROR "-DHAND=NAME is required (the generated hand, e.g. two_finger_ellipse)")
endif()
if(NOT HAND_DIR)
  set(HAND_DIR "${CMAKE_CURRENT_SOURCE_DIR}/${HAND}")
endif()
if(NOT SAMPLES_DIR)
  set(SAMPLES_DIR "${CMAKE_CURRENT_SOURCE_DIR}")
endif()
get_filename_component(HAND_DIR "${HAND_DIR}" ABSOLUTE)
get_filename_component(SAMPLES_DIR "${SAMPLES_DIR}" ABSOLUTE)
foreach(f "${HAND_DIR}/CMakeLists.txt" "${HAND_DIR}/${HAND}.h" "${SAMPLES_DIR}/samples.h")
  if(NOT EXISTS "${f}")
    message(FATAL_ERROR "${f} not found (rollgen generate SPEC --real float writes the hand's folder, "
                        "rollgen firmware SPEC writes samples.h)")
  endif()
endforeach()
if(NOT CMAKE_C_COMPILER_ID STREQUAL "GNU" OR NOT CMAKE_CROSSCOMPILING)
  message(WARNING "the example firmware is for arm-none-eabi-gcc: -DCMAKE_TOOLCHAIN_FILE=${CMAKE_CURRENT_SOURCE_DIR}/arm-none-eabi.cmake")
endif()

# Directory-wide, so that the hand's library (added below) is compiled with them too: the
# measured code generation (whatever CMAKE_BUILD_TYPE adds, these come last), one section per
# function and object (the link drops what is not called), the frames for the stack analysis
# (-fstack-usage: a .su beside each object) and the strict warnings.
add_compile_options(-O2 -fno-math-errno -ffp-contract=off -ffunction-sections -fdata-sections -fstack-usage)
if(RG_STRICT)
  add_compile_options(-Wall -Wextra -Wpedantic -Wfloat-equal -Werror)
endif()
set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)

# the generated library: target ${HAND}
add_subdirectory("${HAND_DIR}" hand)

set(RG_LD "${CMAKE_CURRENT_SOURCE_DIR}/mps2_an386.ld")
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${SAMPLES_DIR}/samples.h" "${HAND_DIR}/${HAND}.h")

# the board: vector table, reset handler, semihosting
add_library(rg_board OBJECT startup.c semihost.c)
# main.c, shared by NAME_firmware and NAME_entries
add_library(rg_main OBJECT main.c)
target_compile_definitions(rg_main PRIVATE HAND=${HAND})
target_include_directories(rg_main PRIVATE "${SAMPLES_DIR}" "${CMAKE_CURRENT_SOURCE_DIR}")
target_link_libraries(rg_main PRIVATE ${HAND})

function(rg_firmware target output)
  add_executable(${target} ${ARGN} $<TARGET_OBJECTS:rg_board>)
  target_link_libraries(${target} PRIVATE ${HAND})
  target_link_options(${target} PRIVATE -nostartfiles "-T${RG_LD}" -Wl,--gc-sections
                      "-Wl,-Map=${CMAKE_CURRENT_BINARY_DIR}/${output}.map")
  set_target_properties(${target} PROPERTIES OUTPUT_NAME ${output} SUFFIX .elf LINK_DEPENDS "${RG_LD}")
endfunction()

rg_firmware(${HAND}_firmware ${HAND} $<TARGET_OBJECTS:rg_main>)

# every public function of the hand kept in the link: each NAME_f( of NAME.h outside comments and
# macros (a name that is not a function is harmless: --undefined only roots the link)
file(STRINGS "${HAND_DIR}/${HAND}.h" rg_decls REGEX "${HAND}_[A-Za-z0-9_]+\\(")
set(RG_ENTRY_POINTS "")
foreach(decl IN LISTS rg_decls)
  if(NOT decl MATCHES "^[ \t]*(#|/\\*|\\*|//)")
    string(REGEX MATCHALL "${HAND}_[A-Za-z0-9_]+\\(" calls "${decl}")
    foreach(c IN LISTS calls)
      string(REPLACE "(" "" c "${c}")
      list(APPEND RG_ENTRY_POINTS "${c}")
    endforeach()
  endif()
endforeach()
list(REMOVE_DUPLICATES RG_ENTRY_POINTS)
rg_firmware(${HAND}_entries ${HAND}_entries $<TARGET_OBJECTS:rg_main>)
foreach(e IN LISTS RG_ENTRY_POINTS)
  target_link_options(${HAND}_entries PRIVATE "-Wl,--undefined=${e}")
endforeach()

# the 1 kHz control loop: the hand's state estimate and samples.h recorded as a loop (RG_LOOP)
file(STRINGS "${SAMPLES_DIR}/samples.h" rg_loop REGEX "^#define RG_LOOP ")
if(rg_loop AND "${HAND}_estimate" IN_LIST RG_ENTRY_POINTS)
  rg_firmware(${HAND}_loop ${HAND}_loop loop_main.c)
  target_compile_definitions(${HAND}_loop PRIVATE HAND=${HAND})
  target_include_directories(${HAND}_loop PRIVATE "${SAMPLES_DIR}" "${CMAKE_CURRENT_SOURCE_DIR}")
else()
  message(STATUS "${HAND}_loop not built: it needs ${HAND}_estimate and a samples.h of consecutive samples "
                 "(rollgen firmware SPEC --measure interrupt)")
endif()
