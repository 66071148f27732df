# Dependencies from Debian 12 packages (see docs/toolchain notes in README).
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.2 REQUIRED)
find_package(PkgConfig REQUIRED)

# Ipopt ships a .pc file but no CMake config.
pkg_check_modules(IPOPT REQUIRED IMPORTED_TARGET ipopt)
add_library(dercoord::ipopt INTERFACE IMPORTED)
target_link_libraries(dercoord::ipopt INTERFACE PkgConfig::IPOPT)
# SYSTEM: Ipopt's headers are noisy under -Wextra.
get_target_property(_ipopt_inc PkgConfig::IPOPT INTERFACE_INCLUDE_DIRECTORIES)
set_target_properties(dercoord::ipopt PROPERTIES INTERFACE_SYSTEM_INCLUDE_DIRECTORIES "${_ipopt_inc}")

# SuiteSparse 5.x has neither CMake config nor .pc file on Debian 12.
find_path(SUITESPARSE_INCLUDE_DIR klu.h PATH_SUFFIXES suitesparse REQUIRED)
# ldl: the simplicial LDL' behind dercoord's Ipopt linear solver (sparse_ldl.hpp).
set(_ss_libs klu btf umfpack cholmod ldl amd colamd camd ccolamd suitesparseconfig)
set(SUITESPARSE_LIBRARIES "")
foreach(_lib IN LISTS _ss_libs)
  find_library(SUITESPARSE_${_lib}_LIBRARY NAMES ${_lib} REQUIRED)
  list(APPEND SUITESPARSE_LIBRARIES ${SUITESPARSE_${_lib}_LIBRARY})
endforeach()
add_library(dercoord::suitesparse INTERFACE IMPORTED)
target_include_directories(dercoord::suitesparse SYSTEM INTERFACE ${SUITESPARSE_INCLUDE_DIR})
target_link_libraries(dercoord::suitesparse INTERFACE ${SUITESPARSE_LIBRARIES})
