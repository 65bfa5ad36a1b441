// The processor level a build targets (CMakeLists.txt, CUFFWATCH_X86_LEVEL; README, "Processors"): a build for
// x86-64-v3 started on a processor without AVX2 and FMA stops at once with exit code 78 and says how to rebuild,
// instead of dying of SIGILL in the middle of a computation; a build for any x86-64 runs there. The older and newer
// processors are emulated by qemu-user (scripts/packages.txt, [test]): Nehalem (2008, SSE4.2, no AVX) and Haswell
// (2013, the first with x86-64-v3).
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { spawnSync } from 'node:child_process';
import { serverBinary } from '../support/server.mjs';

function run(command, args) {
  const r = spawnSync(command, args, { encoding: 'utf8', timeout: 60000 });
  if (r.error) throw new Error(`${command} ${args.join(' ')}: ${r.error.message}`);
  return { status: r.status, signal: r.signal, stdout: r.stdout || '', stderr: r.stderr || '' };
}

function builtFor() {
  const v = run(serverBinary, ['--version']);
  assert.equal(v.status, 0, `--version: ${v.stderr}`);
  const m = v.stdout.match(/\(built for (x86-64(?:-v3)?)\)/);
  assert.ok(m, `--version names the processor level it is built for: ${v.stdout}`);
  return m[1];
}

const emulated = (cpu) => run('qemu-x86_64', ['-cpu', cpu, serverBinary, '--version']);

test('the build names its processor level, and runs or refuses to run on a processor without AVX2 accordingly', () => {
  const level = builtFor();
  const old = emulated('Nehalem');
  const detail = `built for ${level}; on Nehalem: status ${old.status} signal ${old.signal}\nstdout: ${old.stdout}\nstderr: ${old.stderr}`;
  assert.equal(old.signal, null, `no crash by signal: ${detail}`);
  if (level === 'x86-64-v3') {
    assert.equal(old.status, 78, `a v3 build refuses a pre-AVX processor with exit code 78: ${detail}`);
    assert.match(old.stderr, /x86-64-v3 instructions \(AVX2, FMA, BMI2\), which this processor does not have/, detail);
    assert.match(old.stderr, /-DCUFFWATCH_X86_LEVEL=x86-64/, `the message says how to rebuild: ${detail}`);
    assert.doesNotMatch(old.stdout, /cuffwatch \d/, `nothing ran past the check: ${detail}`);
  } else {
    assert.equal(old.status, 0, `a build for any x86-64 runs on a pre-AVX processor: ${detail}`);
    assert.match(old.stdout, /cuffwatch \d/, detail);
  }
});

test('a processor with x86-64-v3 runs the build', () => {
  const r = emulated('Haswell');
  assert.equal(r.status, 0, `on Haswell: status ${r.status} signal ${r.signal}\nstderr: ${r.stderr}`);
  assert.match(r.stdout, /cuffwatch \d+\.\d+\.\d+ \(built for x86-64(-v3)?\)/);
});
