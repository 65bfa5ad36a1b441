// NumPy .npy files (format 1.0/2.0, little-endian float64, C order): the exchange format of the authors'
// strain maps.
#pragma once

#include <string>
#include <vector>

namespace cuffwatch::maps {

struct NpyArray {
  std::vector<std::size_t> shape;
  std::vector<double> values;   // C order
  double at(std::size_t i, std::size_t j, std::size_t k) const { return values[(i * shape[1] + j) * shape[2] + k]; }
};

// Throws std::runtime_error naming the file and what is wrong (dtype, order, truncation).
NpyArray read_npy(const std::string& path);
void write_npy(const std::string& path, const NpyArray& a);

}  // namespace cuffwatch::maps
