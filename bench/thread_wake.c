/* How soon a second thread runs a job: a futex wake to a sleeping thread against a new POSIX thread
 * (pthread_create), 500 tries each, after a gap of ARGV[1] microseconds. The numbers behind
 * warpmorph/solve/worker.py's helper thread (bench/NOTES.md, "Third session").
 *   gcc -O2 -pthread -o thread_wake bench/thread_wake.c && for g in 100 1000 10000; do ./thread_wake $g; done
 * Linux only (futex); nested function: GCC. */
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include <unistd.h>
#include <sys/syscall.h>
#include <linux/futex.h>
static double now(){struct timespec t;clock_gettime(CLOCK_MONOTONIC,&t);return t.tv_sec+1e-9*t.tv_nsec;}
static int seq=0, sleeping=0, posted=0; static volatile double t_claim;
static void* worker(void*_){for(;;){int s=__atomic_load_n(&seq,__ATOMIC_ACQUIRE);
 if(__atomic_load_n(&posted,__ATOMIC_ACQUIRE)){t_claim=now();__atomic_store_n(&posted,0,__ATOMIC_RELEASE);continue;}
 __atomic_store_n(&sleeping,1,__ATOMIC_SEQ_CST); if(!__atomic_load_n(&posted,__ATOMIC_SEQ_CST)) syscall(SYS_futex,&seq,FUTEX_WAIT_PRIVATE,s,0,0,0); __atomic_store_n(&sleeping,0,__ATOMIC_SEQ_CST);}}
static void* nothing(void*_){t_claim=now();return 0;}
int main(int argc,char**argv){int gap=atoi(argv[1]);pthread_t w;pthread_create(&w,0,worker,0);usleep(1000);
 double lat[500],cr[500];
 for(int r=0;r<500;r++){usleep(gap);double t0=now();__atomic_store_n(&posted,1,__ATOMIC_SEQ_CST);__atomic_add_fetch(&seq,1,__ATOMIC_SEQ_CST);
  if(__atomic_load_n(&sleeping,__ATOMIC_SEQ_CST))syscall(SYS_futex,&seq,FUTEX_WAKE_PRIVATE,1,0,0,0);
  while(__atomic_load_n(&posted,__ATOMIC_ACQUIRE));lat[r]=t_claim-t0;}
 for(int r=0;r<500;r++){usleep(gap);double t0=now();pthread_t h;pthread_create(&h,0,nothing,0);pthread_join(h,0);cr[r]=t_claim-t0;}
 int c(const void*a,const void*b){double x=*(double*)a,y=*(double*)b;return x<y?-1:x>y;}
 qsort(lat,500,8,c);qsort(cr,500,8,c);
 printf("gap %d us: futex wake->run median %.1f us p90 %.1f; pthread_create->run median %.1f p90 %.1f\n",gap,lat[250]*1e6,lat[450]*1e6,cr[250]*1e6,cr[450]*1e6);}
