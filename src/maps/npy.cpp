#include "cuffwatch/maps/npy.hpp"

#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace cuffwatch::maps {

NpyArray read_npy(const std::string& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) throw std::runtime_error(path + ": cannot read the file");
  const auto file_size = static_cast<std::size_t>(in.tellg());
  in.seekg(0);
  char magic[8];
  in.read(magic, 8);
  if (!in || std::memcmp(magic, "\x93NUMPY", 6) != 0) throw std::runtime_error(path + ": not a .npy file");
  if (magic[6] != 1 && magic[6] != 2 && magic[6] != 3)
    throw std::runtime_error(path + ": unsupported .npy version " + std::to_string(static_cast<int>(magic[6])));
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
  const std::size_t data_offset = (magic[6] == 1 ? 10 : 12) + header_len;
  if (!in || data_offset > file_size) throw std::runtime_error(path + ": truncated header");
  std::string header(header_len, '\0');
  in.read(header.data(), static_cast<std::streamsize>(header_len));
  if (!in) throw std::runtime_error(path + ": truncated header");
  if (header.find("'descr': '<f8'") == std::string::npos) throw std::runtime_error(path + ": only little-endian float64 is supported");
  if (header.find("'fortran_order': False") == std::string::npos) throw std::runtime_error(path + ": only C order is supported");
  const auto key = header.find("'shape'");
  const auto open = key == std::string::npos ? key : header.find('(', key);
  const auto close = open == std::string::npos ? open : header.find(')', open);
  if (close == std::string::npos) throw std::runtime_error(path + ": the header has no shape");
  NpyArray a;
  std::stringstream dims(header.substr(open + 1, close - open - 1));
  // The element count must match the bytes that follow the header: checked before anything is allocated.
  const std::size_t available = (file_size - data_offset) / sizeof(double);
  std::size_t total = 1;
  for (std::string part; std::getline(dims, part, ',');) {
    const auto first = part.find_first_not_of(" ");
    if (first == std::string::npos) continue;
    const auto last = part.find_last_not_of(" ");
    const std::string digits = part.substr(first, last - first + 1);
    if (digits.empty() || digits.size() > 12 || digits.find_first_not_of("0123456789") != std::string::npos)
      throw std::runtime_error(path + ": the shape has a dimension that is not a number: '" + digits + "'");
    const std::size_t n = std::stoull(digits);
    a.shape.push_back(n);
    if (n != 0 && total > available / n + 1) throw std::runtime_error(path + ": the shape claims more values than the file holds");
    total *= n;
  }
  if (total > available) throw std::runtime_error(path + ": truncated data (the shape needs " + std::to_string(total) + " values, the file holds " +
                                                  std::to_string(available) + ")");
  a.values.resize(total);
  in.read(reinterpret_cast<char*>(a.values.data()), static_cast<std::streamsize>(total * sizeof(double)));
  if (!in) throw std::runtime_error(path + ": truncated data");
  return a;
}

void write_npy(const std::string& path, const NpyArray& a) {
  // As numpy writes it: (48, 45, 36), and (n,) for one dimension.
  std::string shape = "(";
  for (std::size_t i = 0; i < a.shape.size(); ++i) shape += (i ? ", " : "") + std::to_string(a.shape[i]);
  shape += a.shape.size() == 1 ? ",)" : ")";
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
