// An independent check of `echelon-bench wake-graph` (BENCHMARKS.md, "The bare wake graph"),
// sharing no code with it: what a futex wake-up costs the woken process at a cadence. A parent
// wakes a child every period_us (absolute CLOCK_MONOTONIC deadlines) through a futex in a
// shared anonymous mapping; the child reports its own CPU time (getrusage) per wake. Period 0 is
// a hot ping-pong (the child answers, the parent waits for the answer), the bench's floor.
//
//   cc -O2 -o /tmp/wake bench/wake.c
//   /tmp/wake 20000 500                # 50 Hz, unpinned
//   taskset -c 0 /tmp/wake 20000 500   # 50 Hz, both on vCPU 0
//   taskset -c 0 /tmp/wake 0 200000    # hot ping-pong on vCPU 0
#define _GNU_SOURCE
#include <linux/futex.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
static long fx(_Atomic uint32_t *w, int op, uint32_t v) { return syscall(SYS_futex, w, op, v, NULL, NULL, 0); }
int main(int argc, char **argv) {
  long period = atol(argv[1]), n = atol(argv[2]);
  _Atomic uint32_t *w = mmap(NULL, 4096, PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
  _Atomic uint32_t *ack = w + 32;
  pid_t c = fork();
  if (c == 0) {
    uint32_t seen = 0;
    struct rusage r0, r1;
    getrusage(RUSAGE_SELF, &r0);
    while (seen < n) {
      uint32_t v = atomic_load(w);
      if (v == seen) { fx(w, FUTEX_WAIT, seen); continue; }
      seen = v;
      atomic_store(ack, seen);
      if (period == 0) fx(ack, FUTEX_WAKE, 1);
    }
    getrusage(RUSAGE_SELF, &r1);
    double us = (r1.ru_utime.tv_sec - r0.ru_utime.tv_sec + r1.ru_stime.tv_sec - r0.ru_stime.tv_sec) * 1e6 +
                (r1.ru_utime.tv_usec - r0.ru_utime.tv_usec + r1.ru_stime.tv_usec - r0.ru_stime.tv_usec);
    printf("period %ld us: woken process CPU %.2f us per wake over %ld wakes, %ld voluntary switches\n",
           period, us / n, n, r1.ru_nvcsw - r0.ru_nvcsw);
    return 0;
  }
  struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t);
  for (uint32_t k = 1; k <= n; k++) {
    if (period) {
      t.tv_nsec += period * 1000; while (t.tv_nsec >= 1000000000) { t.tv_nsec -= 1000000000; t.tv_sec++; }
      clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &t, NULL);
    }
    atomic_store(w, k); fx(w, FUTEX_WAKE, 1);
    if (period == 0) while (atomic_load(ack) != k) fx(ack, FUTEX_WAIT, k - 1);
  }
  waitpid(c, NULL, 0);
  return 0;
}
