cmake_minimum_required(VERSION 3.20)
project(nmpc VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
# Anything timed is built with -O2 (SPEC: release builds for timing).
set(CMAKE_CXX_FLAGS_RELEASE "-O2 -DNDEBUG")

option(NMPC_BUILD_TESTS "Build the GoogleTest suite" ON)
option(NMPC_BUILD_BENCHMARKS "Build the Google Benchmark executables" ON)
option(NMPC_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(NMPC_WERROR "Treat warnings as errors" OFF)
option(NMPC_FUZZ "Build the libFuzzer targets (clang only)" OFF)
# The Python package needs Debian's python3 with numpy, and pybind11 (python3-numpy, pybind11-dev).
# Sanitized builds leave it out: an uninstrumented interpreter cannot load an ASan library.
if(EXISTS /usr/bin/python3)
  set(_nmpc_python_default /usr/bin/python3)
else()
  find_program(_nmpc_python_default python3)
endif()
set(NMPC_PYTHON "${_nmpc_python_default}" CACHE FILEPATH "The Python interpreter the package is built for")
set(_nmpc_python_ok OFF)
if(NMPC_PYTHON AND NOT NMPC_SANITIZE AND NOT NMPC_FUZZ)
  execute_process(COMMAND ${NMPC_PYTHON} -c "import numpy, sys; print('%d.%d' % sys.version_info[:2])"
    RESULT_VARIABLE _rc OUTPUT_VARIABLE NMPC_PYTHON_VERSION OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  if(_rc EQUAL 0)
    set(Python_EXECUTABLE ${NMPC_PYTHON})
    set(PYBIND11_FINDPYTHON ON)
    find_package(pybind11 2.6 CONFIG QUIET)
    if(pybind11_FOUND)
      set(_nmpc_python_ok ON)
    endif()
  endif()
endif()
option(NMPC_BUILD_PYTHON "Build the Python package nmpc (on when pybind11 and numpy are found)" ${_nmpc_python_ok})
if(NMPC_BUILD_PYTHON AND NOT _nmpc_python_ok)
  message(FATAL_ERROR "NMPC_BUILD_PYTHON needs pybind11 and ${NMPC_PYTHON} with numpy "
                      "(Debian: apt-get install pybind11-dev python3-pybind11 python3-dev python3-numpy)")
endif()

include(cmake/nmpc_warnings.cmake)
include(GNUInstallDirs)
set(CMAKE_INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(PkgConfig REQUIRED)
pkg_check_modules(IPOPT REQUIRED IMPORTED_TARGET ipopt)
find_package(tomlplusplus REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_library(SUNDIALS_CVODES sundials_cvodes REQUIRED)
find_library(SUNDIALS_NVECSERIAL sundials_nvecserial REQUIRED)
find_library(SUNDIALS_SUNMATRIXDENSE sundials_sunmatrixdense REQUIRED)
find_library(SUNDIALS_SUNLINSOLDENSE sundials_sunlinsoldense REQUIRED)
find_path(SUNDIALS_INCLUDE_DIR cvodes/cvodes.h REQUIRED)

if(NMPC_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
if(NMPC_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "NMPC_FUZZ needs clang (libFuzzer)")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

# The library: one folder per stage of the data flow (model -> ... -> report).
file(GLOB_RECURSE NMPC_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
# Shared, so that IPOPT, SUNDIALS and the parsers stay private dependencies of the installed package.
add_library(nmpc SHARED ${NMPC_SOURCES})
add_library(nmpc::nmpc ALIAS nmpc)
target_include_directories(nmpc PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_include_directories(nmpc PRIVATE ${SUNDIALS_INCLUDE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(nmpc PUBLIC Eigen3::Eigen
  PRIVATE PkgConfig::IPOPT tomlplusplus::tomlplusplus nlohmann_json::nlohmann_json
  ${SUNDIALS_CVODES} ${SUNDIALS_NVECSERIAL} ${SUNDIALS_SUNMATRIXDENSE} ${SUNDIALS_SUNLINSOLDENSE}
  ${CMAKE_DL_LIBS})
nmpc_set_warnings(nmpc)
target_compile_definitions(nmpc PRIVATE NMPC_BUILD_TYPE="${CMAKE_BUILD_TYPE}"
  NMPC_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
# The compiler and flags that build a scenario file's text model (src/model/model_jit.cpp): the
# Release flags of this build, whatever the build type of the library itself.
get_target_property(NMPC_JIT_EIGEN_INCLUDE Eigen3::Eigen INTERFACE_INCLUDE_DIRECTORIES)
list(GET NMPC_JIT_EIGEN_INCLUDE 0 NMPC_JIT_EIGEN_INCLUDE)
set(NMPC_JIT_FLAGS -std=c++20 -O2 -DNDEBUG -fPIC -shared -fvisibility=hidden -fvisibility-inlines-hidden)
string(REPLACE ";" "\\n" NMPC_JIT_FLAGS_LINES "${NMPC_JIT_FLAGS}")
configure_file(cmake/nmpc_jit_config.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/generated/nmpc_jit_config.hpp @ONLY)
target_include_directories(nmpc PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
set_target_properties(nmpc PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR})

# The command-line program.
file(GLOB_RECURSE NMPC_APP_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/apps/nmpc/*.cpp)
add_executable(nmpc_cli ${NMPC_APP_SOURCES})
set_target_properties(nmpc_cli PROPERTIES OUTPUT_NAME nmpc)
target_link_libraries(nmpc_cli PRIVATE nmpc CLI11::CLI11 nlohmann_json::nlohmann_json)
target_compile_definitions(nmpc_cli PRIVATE NMPC_VERSION="${PROJECT_VERSION}"
  NMPC_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
nmpc_set_warnings(nmpc_cli)
# Open MPI for `mpirun -n K nmpc sweep`; without it the sweep runs on worker processes only.
# The C API through the C++ compiler (the project enables no C); MPI's C++ bindings are not used.
set(MPI_CXX_SKIP_MPICXX ON)
find_package(MPI COMPONENTS CXX QUIET)
if(MPI_CXX_FOUND)
  target_link_libraries(nmpc_cli PRIVATE MPI::MPI_CXX)
  target_compile_definitions(nmpc_cli PRIVATE NMPC_WITH_MPI=1)
  message(STATUS "nmpc sweep: MPI found (${MPI_CXX_LIBRARIES})")
else()
  message(STATUS "nmpc sweep: MPI not found, mpirun is not supported")
endif()

if(NMPC_BUILD_PYTHON)
  set(NMPC_PYTHON_BUILD_DIR ${PROJECT_BINARY_DIR}/python)
  add_subdirectory(python)
endif()
if(NMPC_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(NMPC_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()
if(NMPC_FUZZ)
  add_subdirectory(tests/fuzz)
endif()

# Installation: headers, library, the program and a CMake package giving nmpc::nmpc.
install(DIRECTORY include/nmpc DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS nmpc EXPORT nmpcTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(TARGETS nmpc_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(FILES examples/vdp.toml examples/cstr.toml examples/vdp_text.toml examples/cstr_text.toml
  examples/quadrotor.toml examples/quadruple_tank.toml examples/vdp_sweep.toml examples/cstr_k0_sweep.toml
  examples/cartpole.toml examples/chain_of_masses.toml examples/fishing.toml
  DESTINATION ${CMAKE_INSTALL_DATADIR}/nmpc/examples)
install(PROGRAMS scripts/plot_runs.py scripts/plot_sweep.py DESTINATION ${CMAKE_INSTALL_DATADIR}/nmpc/scripts)
install(EXPORT nmpcTargets NAMESPACE nmpc:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/nmpc)
include(CMakePackageConfigHelpers)
configure_package_config_file(cmake/nmpcConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/nmpcConfig.cmake INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/nmpc)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/nmpcConfigVersion.cmake
  COMPATIBILITY SameMajorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/nmpcConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/nmpcConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/nmpc)
