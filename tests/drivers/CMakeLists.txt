# Tests of drivers
