// Text helpers for UTF-8 strings people type: case folding for search and sorting of names.
#pragma once

#include <string>
#include <string_view>

namespace cuffwatch::common {

// Lower-cases ASCII, Latin-1, Latin Extended-A, Greek and Cyrillic capitals (the scripts of the names a
// European clinic records); other code points pass unchanged. Input is assumed valid UTF-8.
std::string fold_case(std::string_view utf8);

// A number typed on a command line or in a form: the whole text must be one finite decimal number (no trailing
// characters, no NaN or infinity). Writes `value` only on success.
bool parse_finite_number(std::string_view text, double& value);

}  // namespace cuffwatch::common
