// The product's own model files (JSON, format "cuffwatch-model", format_version 1): a complete Model plus where
// it came from (source file, its SHA-256, licence, attribution), and one loader for these and .osim files alike.
#pragma once

#include <optional>
#include <string>

#include "cuffwatch/model/model.hpp"
#include "cuffwatch/model/osim_reader.hpp"

namespace cuffwatch::model {

inline constexpr const char* kModelFileFormat = "cuffwatch-model";
inline constexpr int kModelFileFormatVersion = 1;
// Names the converter that wrote a file. Bumped whenever the same .osim would convert to different text, so a
// shipped file written by an older converter shows up as stale (tests/unit/model_file_test.cpp).
inline constexpr const char* kModelFileConverter = "cuffwatch-model convert 1";

// Where a model file's content came from: what a licence such as CC BY 4.0 asks a derived file to say.
struct ModelFileHeader {
  std::string source_file;     // the .osim it was converted from (file name only, no directory)
  std::string source_sha256;   // of that file's bytes, 64 lower-case hex digits
  std::string licence;         // e.g. "CC BY 4.0", "Apache-2.0"
  std::string attribution;     // authors and origin
  std::string converter;       // which converter wrote the file (kModelFileConverter)
};

// A loaded model and, for a product file, its header (none for an .osim).
struct ModelFile {
  Model model;
  std::optional<ModelFileHeader> header;
};

// The file's text (2-space indents, arrays of numbers on one line; every double written in its shortest form
// that reads back to the same bits). ModelError when the model holds something the format cannot carry
// (a NaN or an infinity outside the actuators' control bounds, a name that is not UTF-8), naming where.
std::string write_model_json(const Model& model, const ModelFileHeader& header);
void write_model_file(const std::string& path, const Model& model, const ModelFileHeader& header);

// Reads an .osim file and fills the header: the source's file name and SHA-256, the given licence and
// attribution (both required: ModelError when empty), and kModelFileConverter.
ModelFile convert_osim_file(const std::string& osim_path, const std::string& licence, const std::string& attribution);

// Product-format text. Errors are ModelErrors "SOURCE: at /json/pointer: what is wrong" (missing key, wrong type,
// index out of range, non-finite number, unknown format_version, ...), or "SOURCE: not valid JSON: ... line L,
// column C ..."; every index is checked, so a model that loads is safe to compute with. The model's
// source_file is `source_name`.
ModelFile read_model_json(const std::string& text, const std::string& source_name);

// Either format, decided by the content (an XML document is read as .osim, a JSON object as a product file);
// when the content is neither, by the extension (.osim/.xml: the .osim reader's error, else the JSON one).
ModelFile load_model_string(const std::string& text, const std::string& source_name);
ModelFile load_model_file(const std::string& path);
// The model of load_model_file: what every tool and loader uses.
Model read_model_file(const std::string& path);

// SHA-256 of `bytes` as 64 lower-case hex digits (libsodium).
std::string sha256_hex(const std::string& bytes);

}  // namespace cuffwatch::model
