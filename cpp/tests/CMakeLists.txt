# ctest: unit, contract and learning tests.
include(GoogleTest)
