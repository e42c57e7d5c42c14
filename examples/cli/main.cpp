// conformal-pose: the library behind a JSON-on-stdin / JSON-on-stdout tool (docs/design.md section 4).
// Any failure: exit code 2, one line on stderr, nothing on stdout (see dispatch.hpp).
#include "dispatch.hpp"

int main(int argc, char** argv) { return cp_cli::dispatch(argc, argv); }
