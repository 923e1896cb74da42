"""The fork/join helpers shared by the CPU kernels' native code (C++ snippets),
and the loop of the process-wide helper thread (``worker_loop_kernel``).

``on_two_threads(job, arg, here)``: ``job(arg)`` on a second thread while
``here()`` runs on this one. Two ways to get that thread:

- ``ON_TWO_THREADS_WORKER`` (needs a ``worker`` argument in scope, the address
  of the control block of ``warpmorph.solve.worker``, or 0): the job is handed
  to the helper thread that waits in ``worker_loop_kernel`` (it spins a short
  while after each job, then sleeps on a futex). After ``here()``, a job the
  helper has not taken yet is taken back and run on this thread, so a late or
  descheduled helper costs about nothing; a job it took is waited for. One
  caller at a time uses the helper (a try-lock); another one, or any caller
  while the helper is not running, falls back to the next way.
- ``ON_TWO_THREADS`` (``create`` and ``join`` in scope, the addresses of
  pthread_create and pthread_join, ``warpmorph.solve.subtrees.pthread_addresses``,
  since a kernel cannot include system headers): a new POSIX thread for the
  job, joined after ``here()`` (10-56 us a phase on this project's 2-core
  VM). Where no thread starts (``create`` is 0 or ``pthread_create`` fails)
  ``job(arg)`` runs on this one after ``here()``.

Either way ``job(arg)`` and ``here()`` each run exactly once, and the caller
returns only after both are done. CPU only: put them inside
``#if !defined(__CUDA_ARCH__)``.
"""

import warp as wp

#: The helper's control block (``warpmorph.solve.worker`` allocates it as 32
#: int64, zeroed). ``state``: 0 free, 1 a job posted, 2 taken by the helper,
#: 3 done; ``seq``: the futex word, bumped on every post and on stop;
#: ``alive``: 1 while the helper's loop runs; ``owner``: the callers' try-lock;
#: ``spin``: pause instructions the helper spins before it sleeps;
#: ``futex``: the futex system call's number; ``served``: jobs the helper ran;
#: the placement fields (``getcpu_fn`` ... ``allowed``): a caller that finds the
#: helper last seen on its own CPU moves it to the other CPUs of the process
#: (``sched_setaffinity`` on the helper's thread) before it posts.
_CONTROL = r"""
    struct WorkerControl {
        int32_t state, seq, sleeping, stop, alive, owner, spin, futex;
        int64_t served, taken_back;
        void* (*job)(void*); void* arg;
        long (*syscall_fn)(long, ...); int32_t (*yield_fn)();
        int32_t (*getcpu_fn)();  // sched_getcpu, or null: placement not watched
        int64_t helper_tid;  // the helper's thread id (its loop sets it)
        int32_t helper_cpu, caller_cpu;  // where each was last seen (-1: not known)
        int32_t affinity_nr, gettid_nr;  // sched_setaffinity's and gettid's system call numbers
        int64_t moves;  // times a caller moved the helper off its own CPU
        int32_t mask_words;  // 64-bit words of the allowed CPUs' mask (at most 16)
        int32_t yield_spin;  // pauses after spin, yielding the CPU every 256, before it sleeps
        uint64_t allowed[16];  // the CPUs this process may use
    };
    // the helper off the caller's CPU: on this project's VM the scheduler often wakes it on its waker's
    // CPU, where it only time-shares with the caller (bench/NOTES.md, fourth session)
    auto move_helper_off = [](WorkerControl* w, int32_t here) {
        if (here < 0 || here >= 64 * w->mask_words || w->helper_tid <= 0) return;
        uint64_t mask[16];
        bool any = false;
        for (int q = 0; q < w->mask_words; ++q) mask[q] = w->allowed[q];
        mask[here / 64] &= ~(1ULL << (here % 64));
        for (int q = 0; q < w->mask_words; ++q) any = any || mask[q] != 0;
        if (any && w->syscall_fn((long)w->affinity_nr, (long)w->helper_tid, (long)(8 * w->mask_words), mask) == 0) {
            w->moves += 1;
            __atomic_store_n(&w->helper_cpu, -1, __ATOMIC_RELAXED);
        }
    };
    auto cpu_relax = [] {
#if defined(__x86_64__) || defined(__i386__)
        __builtin_ia32_pause();
#elif defined(__aarch64__)
        asm volatile("yield");
#endif
    };
"""

_PTHREAD = r"""
        typedef int32_t (*create_t)(unsigned long*, const void*, void* (*)(void*), void*);
        typedef int32_t (*join_t)(unsigned long, void**);
        unsigned long helper = 0;
        const bool forked = create != 0 && ((create_t)create)(&helper, nullptr, job, arg) == 0;
        here();
        if (forked) ((join_t)join)(helper, nullptr); else job(arg);
"""

ON_TWO_THREADS = r"""
    auto on_two_threads = [&](void* (*job)(void*), void* arg, auto&& here) {
""" + _PTHREAD + r"""
    };
"""

ON_TWO_THREADS_WORKER = _CONTROL + r"""
    auto on_two_threads = [&](void* (*job)(void*), void* arg, auto&& here) {
        WorkerControl* w = (WorkerControl*)worker;
        int32_t free_ = 0;
        if (w != nullptr && __atomic_load_n(&w->alive, __ATOMIC_ACQUIRE) == 1
                && __atomic_compare_exchange_n(&w->owner, &free_, 1, false, __ATOMIC_ACQUIRE, __ATOMIC_RELAXED)) {
            if (w->getcpu_fn != nullptr) {
                const int32_t here = w->getcpu_fn();
                __atomic_store_n(&w->caller_cpu, here, __ATOMIC_RELAXED);
                if (here == __atomic_load_n(&w->helper_cpu, __ATOMIC_RELAXED)) move_helper_off(w, here);
            }
            w->job = job;
            w->arg = arg;
            __atomic_store_n(&w->state, 1, __ATOMIC_SEQ_CST);
            __atomic_add_fetch(&w->seq, 1, __ATOMIC_SEQ_CST);
            if (__atomic_load_n(&w->sleeping, __ATOMIC_SEQ_CST) != 0)
                w->syscall_fn((long)w->futex, &w->seq, 1L | 128L, 1L, nullptr, nullptr, 0L);  // FUTEX_WAKE_PRIVATE, one
            here();
            int32_t posted = 1;
            if (__atomic_compare_exchange_n(&w->state, &posted, 0, false, __ATOMIC_ACQ_REL, __ATOMIC_ACQUIRE)) {
                w->taken_back += 1;
                job(arg);  // not taken yet: run it here (the helper was late or descheduled)
            } else {
                for (long long spins = 0; __atomic_load_n(&w->state, __ATOMIC_ACQUIRE) != 3; ++spins) {
                    if (spins < 20000) cpu_relax(); else w->yield_fn();  // descheduled helper: give the core up
                }
                __atomic_store_n(&w->state, 0, __ATOMIC_RELAXED);
            }
            __atomic_store_n(&w->owner, 0, __ATOMIC_RELEASE);
            return;
        }
""" + _PTHREAD + r"""
    };
"""

_WORKER_LOOP = r"""
#if !defined(__CUDA_ARCH__)
""" + _CONTROL + r"""
    WorkerControl* w = (WorkerControl*)control;
    if (w->getcpu_fn != nullptr) {
        w->helper_tid = w->syscall_fn((long)w->gettid_nr);
        __atomic_store_n(&w->helper_cpu, w->getcpu_fn(), __ATOMIC_RELAXED);
    }
    __atomic_store_n(&w->alive, 1, __ATOMIC_RELEASE);
    int32_t idle = 0;
    for (;;) {
        const int32_t seen = __atomic_load_n(&w->seq, __ATOMIC_ACQUIRE);
        if (__atomic_load_n(&w->stop, __ATOMIC_ACQUIRE) != 0) break;
        int32_t posted = 1;
        if (__atomic_load_n(&w->state, __ATOMIC_ACQUIRE) == 1
                && __atomic_compare_exchange_n(&w->state, &posted, 2, false, __ATOMIC_ACQ_REL, __ATOMIC_ACQUIRE)) {
            if (w->getcpu_fn != nullptr) __atomic_store_n(&w->helper_cpu, w->getcpu_fn(), __ATOMIC_RELAXED);
            w->job(w->arg);
            w->served += 1;
            __atomic_store_n(&w->state, 3, __ATOMIC_RELEASE);
            idle = 0;
            continue;
        }
        // the next phase of a frame comes within microseconds, the next frame often within a few milliseconds:
        // spin, then spin yielding the CPU to anything else that runs there, then sleep
        const int32_t spin_all = w->spin + w->yield_spin;
        if (idle < spin_all) {
            ++idle;
            cpu_relax();
            if ((idle & 255) == 0) {
                if (w->getcpu_fn != nullptr) {
                    const int32_t here = w->getcpu_fn();
                    __atomic_store_n(&w->helper_cpu, here, __ATOMIC_RELAXED);
                    if (here == __atomic_load_n(&w->caller_cpu, __ATOMIC_RELAXED)) idle = spin_all;  // the caller's CPU
                }
                if (idle > w->spin && idle < spin_all) w->yield_fn();
            }
            continue;
        }
        if (w->getcpu_fn != nullptr) __atomic_store_n(&w->helper_cpu, w->getcpu_fn(), __ATOMIC_RELAXED);
        __atomic_store_n(&w->sleeping, 1, __ATOMIC_SEQ_CST);
        if (__atomic_load_n(&w->state, __ATOMIC_SEQ_CST) != 1 && __atomic_load_n(&w->stop, __ATOMIC_SEQ_CST) == 0)
            // FUTEX_WAIT_PRIVATE while seq is still seen
            w->syscall_fn((long)w->futex, &w->seq, 0L | 128L, (long)seen, nullptr, nullptr, 0L);
        __atomic_store_n(&w->sleeping, 0, __ATOMIC_SEQ_CST);
        idle = 0;
    }
    __atomic_store_n(&w->alive, 0, __ATOMIC_RELEASE);
#endif
"""


@wp.func_native(_WORKER_LOOP)
def _worker_loop(control: wp.uint64): ...


@wp.kernel(enable_backward=False)
def worker_loop_kernel(control: wp.uint64):  # address of the control block (``warpmorph.solve.worker``)
    """The helper thread's loop: runs the jobs posted to ``control`` until its
    ``stop`` is set (launched with dim 1 on the CPU from the helper's own
    Python thread; the launch releases the GIL while it runs)."""
    _worker_loop(control)
