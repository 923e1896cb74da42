"""The fork/join helper shared by the CPU kernels' native code (a C++ snippet, no kernel).

``on_two_threads(job, arg, here)``: ``job(arg)`` on a second POSIX thread
while ``here()`` runs on this one; where no thread starts (``create`` is 0 or
``pthread_create`` fails) ``job(arg)`` runs on this one after ``here()``.
pthread_create and pthread_join come in as addresses (the kernel's ``create``
and ``join`` arguments, ``warpmorph.solve.subtrees.pthread_addresses``), since
a kernel cannot include system headers. CPU only: put it inside
``#if !defined(__CUDA_ARCH__)``.
"""

ON_TWO_THREADS = r"""
    auto on_two_threads = [&](void* (*job)(void*), void* arg, auto&& here) {
        typedef int32_t (*create_t)(unsigned long*, const void*, void* (*)(void*), void*);
        typedef int32_t (*join_t)(unsigned long, void**);
        unsigned long helper = 0;
        const bool forked = create != 0 && ((create_t)create)(&helper, nullptr, job, arg) == 0;
        here();
        if (forked) ((join_t)join)(helper, nullptr); else job(arg);
    };
"""
