#include "cuffwatch/maps/npy.hpp"

#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace cuffwatch::maps {

NpyArray read_npy(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot read the file");
  char magic[8];
  in.read(magic, 8);
  if (!in || std::memcmp(magic, "\x93NUMPY", 6) != 0) throw std::runtime_error(path + ": not a .npy file");
  std::size_t header_len = 0;
  if (magic[6] == 1) {
    unsigned char b[2];
    in.read(reinterpret_cast<char*>(b), 2);
    header_len = b[0] | (b[1] << 8);
  } else {
    unsigned char b[4];
    in.read(reinterpret_cast<char*>(b), 4);
    header_len = b[0] | (b[1] << 8) | (b[2] << 16) | (static_cast<std::size_t>(b[3]) << 24);
  }
  std::string header(header_len, '\0');
  in.read(header.data(), static_cast<std::streamsize>(header_len));
  if (!in) throw std::runtime_error(path + ": truncated header");
  if (header.find("'descr': '<f8'") == std::string::npos) throw std::runtime_error(path + ": only little-endian float64 is supported");
  if (header.find("'fortran_order': False") == std::string::npos) throw std::runtime_error(path + ": only C order is supported");
  const auto open = header.find('(', header.find("'shape'")), close = header.find(')', open);
  NpyArray a;
  std::stringstream dims(header.substr(open + 1, close - open - 1));
  std::size_t total = 1;
  for (std::string part; std::getline(dims, part, ',');)
    if (part.find_first_not_of(" ") != std::string::npos) a.shape.push_back(std::stoul(part)), total *= a.shape.back();
  a.values.resize(total);
  in.read(reinterpret_cast<char*>(a.values.data()), static_cast<std::streamsize>(total * sizeof(double)));
  if (!in) throw std::runtime_error(path + ": truncated data");
  return a;
}

void write_npy(const std::string& path, const NpyArray& a) {
  std::string shape = "(";
  for (std::size_t i = 0; i < a.shape.size(); ++i) shape += std::to_string(a.shape[i]) + (a.shape.size() == 1 || i + 1 < a.shape.size() ? ", " : "");
  if (shape.size() > 1 && shape.back() == ' ' && a.shape.size() > 1) shape.resize(shape.size() - 2);
  shape += ")";
  std::string header = "{'descr': '<f8', 'fortran_order': False, 'shape': " + shape + ", }";
  while ((10 + header.size() + 1) % 64 != 0) header += ' ';
  header += '\n';
  std::ofstream out(path, std::ios::binary);
  if (!out) throw std::runtime_error(path + ": cannot write the file");
  out.write("\x93NUMPY\x01\x00", 8);
  const unsigned char len[2] = {static_cast<unsigned char>(header.size() & 0xff), static_cast<unsigned char>(header.size() >> 8)};
  out.write(reinterpret_cast<const char*>(len), 2);
  out << header;
  out.write(reinterpret_cast<const char*>(a.values.data()), static_cast<std::streamsize>(a.values.size() * sizeof(double)));
  if (!out) throw std::runtime_error(path + ": write failed");
}

}  // namespace cuffwatch::maps
