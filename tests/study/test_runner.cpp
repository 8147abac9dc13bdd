// The study runner end to end (filled in below).
#include <catch2/catch.hpp>
