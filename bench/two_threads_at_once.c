/* Whether this VM runs two busy threads at once: the wall time of two threads of fixed work against one (1.0: two
 * cores; 2.0: the host runs both vCPUs on one core). bench/NOTES.md, fourth session.
 *   gcc -O2 -pthread -o two_threads_at_once bench/two_threads_at_once.c && ./two_threads_at_once */
#include <pthread.h>
#include <stdio.h>
#include <time.h>
static double now(){struct timespec t;clock_gettime(CLOCK_MONOTONIC,&t);return t.tv_sec+1e-9*t.tv_nsec;}
static void* work(void* p){volatile double x=1.0;for(long i=0;i<20000000;i++)x=x*1.0000001+1e-9;return 0;}
int main(){for(int r=0;r<3;r++){double t0=now();work(0);double t1=now();pthread_t a;pthread_create(&a,0,work,0);work(0);pthread_join(a,0);double t2=now();
printf("one %.1f ms, two at once %.1f ms (ratio %.2f)\n",(t1-t0)*1e3,(t2-t1)*1e3,(t2-t1)/(t1-t0));}}
