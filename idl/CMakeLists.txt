# IDL types: generated at build time (see idl/CMakeLists.txt once written).
