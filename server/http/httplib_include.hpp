#pragma once
// cpp-httplib, for every file of the HTTP side. httplib pulls in glibc's
// <resolv.h>, which defines `_res` as a macro; Eigen names function
// parameters `_res`, so the macro goes before any Eigen header follows.
#include <httplib.h>
#undef _res
