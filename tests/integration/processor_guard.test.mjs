// The processor level a build targets (CMakeLists.txt, CUFFWATCH_X86_LEVEL; README, "Processors"): a build for
// x86-64-v3 or x86-64-v4 started on a processor without its instructions stops at once with exit code 78 and says how
// to rebuild, instead of dying of SIGILL in the middle of a computation; a build for any x86-64 runs there. The older
// processors are emulated by qemu-user (scripts/packages.txt, [test]): Nehalem (2008, SSE4.2, no AVX) and Haswell
// (2013, the first with x86-64-v3, no AVX-512). (qemu does not emulate AVX-512: a v4 build runs here natively only,
// in builtFor, on the processor that built it.)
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
  const m = v.stdout.match(/\(built for (x86-64(?:-v[34])?)\)/);
  assert.ok(m, `--version names the processor level it is built for: ${v.stdout}`);
  return m[1];
}

const emulated = (cpu) => run('qemu-x86_64', ['-cpu', cpu, serverBinary, '--version']);

const refusal = (detail, r, level, rebuild) => {
  assert.equal(r.status, 78, `a ${level} build refuses the processor with exit code 78: ${detail}`);
  const what = level === 'x86-64-v4' ? /x86-64-v4 instructions \(AVX-512[^)]*\), which this processor does not have/
                                     : /x86-64-v3 instructions \(AVX2, FMA, BMI2\), which this processor does not have/;
  assert.match(r.stderr, what, detail);
  assert.ok(r.stderr.includes(`-DCUFFWATCH_X86_LEVEL=${rebuild} `), `the message says how to rebuild (${rebuild}): ${detail}`);
  assert.doesNotMatch(r.stdout, /cuffwatch \d/, `nothing ran past the check: ${detail}`);
};
const describe = (level, cpu, r) => `built for ${level}; on ${cpu}: status ${r.status} signal ${r.signal}\nstdout: ${r.stdout}\nstderr: ${r.stderr}`;
// The build's level, and its --version run on the emulated `cpu`, which ends by an exit code, never by a signal.
function runAs(cpu) {
  const level = builtFor();
  const r = emulated(cpu);
  const detail = describe(level, cpu, r);
  assert.equal(r.signal, null, `no crash by signal: ${detail}`);
  return { level, r, detail };
}

test('the build names its processor level, and runs or refuses to run on a processor without AVX2 accordingly', () => {
  const { level, r: old, detail } = runAs('Nehalem');
  if (level === 'x86-64') {
    assert.equal(old.status, 0, `a build for any x86-64 runs on a pre-AVX processor: ${detail}`);
    assert.match(old.stdout, /cuffwatch \d/, detail);
  } else {
    refusal(detail, old, level, 'x86-64');
  }
});

test('a processor with x86-64-v3 but no AVX-512 runs a v3 build and refuses a v4 one', () => {
  const { level, r, detail } = runAs('Haswell');
  if (level === 'x86-64-v4') {
    refusal(detail, r, level, 'x86-64-v3');
  } else {
    assert.equal(r.status, 0, detail);
    assert.match(r.stdout, /cuffwatch \d+\.\d+\.\d+ \(built for x86-64(-v3)?\)/);
  }
});
