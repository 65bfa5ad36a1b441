// Readers for the files the command-line tests compare: OpenSim .sto/.mot tables and float64 C-order .npy arrays.
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';

// A .sto/.mot table: column labels after "endheader" and the numeric rows.
export function readTable(file) {
  const lines = readFileSync(file, 'utf8').split(/\r?\n/);
  const end = lines.findIndex((l) => l.trim() === 'endheader');
  const columns = lines[end + 1].trim().split(/\s+/);
  const rows = lines.slice(end + 2).filter((l) => l.trim()).map((l) => l.trim().split(/\s+/).map(Number));
  return { columns, rows };
}

// float64 C-order .npy (version 1 or 2 header); `at(i, j, k)` indexes a 3-D array.
export function readNpy(file) {
  const b = readFileSync(file);
  const major = b[6];
  const headerLength = major === 1 ? b.readUInt16LE(8) : b.readUInt32LE(8);
  const start = (major === 1 ? 10 : 12) + headerLength;
  const header = b.subarray(major === 1 ? 10 : 12, start).toString('latin1');
  assert.match(header, /'descr': '<f8'/);
  assert.match(header, /'fortran_order': False/);
  const shape = header.match(/'shape': \(([^)]*)\)/)[1].split(',').filter((s) => s.trim()).map(Number);
  const data = new Float64Array(b.buffer.slice(b.byteOffset + start, b.byteOffset + b.length));
  return { shape, data, at: (i, j, k) => data[(i * shape[1] + j) * shape[2] + k] };
}
