find_package(GTest REQUIRED)
include(GoogleTest)

# One executable per test tree; ctest labels follow the tree (unit, crosscheck, regression).
function(nmpc_add_test_tree name label)
  file(GLOB_RECURSE sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${label}/*.cpp)
  if(NOT sources)
    return()
  endif()
  add_executable(${name} ${sources})
  target_link_libraries(${name} PRIVATE nmpc GTest::gtest_main PkgConfig::IPOPT nlohmann_json::nlohmann_json)
  add_dependencies(${name} nmpc_cli)
  # src/ too: the unit tests of internal kernels (src/qp/detail) include their headers.
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/src)
  target_compile_definitions(${name} PRIVATE NMPC_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
    NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}" NMPC_CLI="$<TARGET_FILE:nmpc_cli>")
  nmpc_set_warnings(${name})
  # Text models compiled by the tests share one cache in the build tree (safe across processes).
  gtest_discover_tests(${name} PROPERTIES LABELS ${label} ENVIRONMENT NMPC_CACHE_DIR=${PROJECT_BINARY_DIR}/jit-cache
    DISCOVERY_TIMEOUT 60)
endfunction()

nmpc_add_test_tree(nmpc_unit_tests unit)
nmpc_add_test_tree(nmpc_crosscheck_tests crosscheck)
nmpc_add_test_tree(nmpc_regression_tests regression)

# The installed package, used from a separate project through find_package(nmpc): the worked
# example of a plant that is not built in (examples/custom_model).
add_test(NAME install_consumer
  COMMAND bash ${PROJECT_SOURCE_DIR}/examples/custom_model/run.sh ${PROJECT_BINARY_DIR}
          ${PROJECT_BINARY_DIR}/install_consumer_scratch)
set_tests_properties(install_consumer PROPERTIES LABELS regression TIMEOUT 300 RESOURCE_LOCK nmpc_install)

# The Python package (label `python`): pytest with Debian's python3 on the build tree's package,
# one ctest test per file; they compare with the command line (NMPC_CLI).
if(NMPC_BUILD_PYTHON)
  file(GLOB NMPC_PYTHON_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/python/test_*.py)
  foreach(f ${NMPC_PYTHON_TESTS})
    get_filename_component(n ${f} NAME_WE)
    add_test(NAME python_${n}
      COMMAND ${NMPC_PYTHON} -m pytest -q -p no:cacheprovider ${f}
      WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/python)
    set_tests_properties(python_${n} PROPERTIES LABELS python TIMEOUT 600
      ENVIRONMENT "PYTHONPATH=${NMPC_PYTHON_BUILD_DIR};NMPC_CLI=$<TARGET_FILE:nmpc_cli>;NMPC_SOURCE_DIR=${PROJECT_SOURCE_DIR};NMPC_BUILD_DIR=${PROJECT_BINARY_DIR};PYTHONDONTWRITEBYTECODE=1")
  endforeach()
  # Both install the build tree (cmake --install writes its manifest there): one at a time.
  set_tests_properties(python_test_install PROPERTIES RESOURCE_LOCK nmpc_install)
endif()
if(NMPC_BUILD_PYTHON)
  # The example script runs (shortened) and saves its figure.
  add_test(NAME python_example_compare_methods
    COMMAND ${NMPC_PYTHON} ${PROJECT_SOURCE_DIR}/examples/python/compare_methods.py --steps 10
            --out ${PROJECT_BINARY_DIR}/python_example_compare_methods.png)
  set_tests_properties(python_example_compare_methods PROPERTIES LABELS python TIMEOUT 300
    ENVIRONMENT "PYTHONPATH=${NMPC_PYTHON_BUILD_DIR}"
    PASS_REGULAR_EXPRESSION "figure: .*compare_methods.png|matplotlib is not installed")
endif()
