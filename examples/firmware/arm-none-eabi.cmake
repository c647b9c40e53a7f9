# CMake toolchain file: arm-none-eabi-gcc for a Cortex-M4F (Thumb-2, the single-precision FPU
# fpv4-sp-d16, hard-float calling convention): the target flags of rollgen firmware
# (rollgen.runtime.firmware.ARM_FLAGS; the project adds -O2 -fno-math-errno -ffp-contract=off).
#
#   cmake -S examples/firmware -B build/fw -DCMAKE_TOOLCHAIN_FILE=$PWD/examples/firmware/arm-none-eabi.cmake ...
#
# Any bare-metal Cortex-M4F project can use it (an STM32F4's, for instance).
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)

set(CMAKE_C_COMPILER arm-none-eabi-gcc)
set(CMAKE_ASM_COMPILER arm-none-eabi-gcc)
# CMake's compiler check links a test program, which bare metal cannot without a startup file
# and a linker script: a static library is enough to check the compiler
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)

set(RG_CPU_FLAGS "-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard")
set(CMAKE_C_FLAGS_INIT "${RG_CPU_FLAGS}")
set(CMAKE_ASM_FLAGS_INIT "${RG_CPU_FLAGS}")
# newlib-nano (the small C library); the driver links the multilib of the flags above
set(CMAKE_EXE_LINKER_FLAGS_INIT "--specs=nano.specs")

# find_* search the target's files, never the host's (its programs are the host's)
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)
