/* How soon a sleeping helper runs a posted job when its waker was busy (as a frame's caller is) or asleep
 * during the gap, and what the futex wake costs the waker. ARGV: gap in us, 1 busy / 0 asleep, tries.
 *   gcc -O2 -pthread -o thread_wake_busy bench/thread_wake_busy.c && ./thread_wake_busy 2000 1 200
 * Linux only (futex). bench/NOTES.md, fourth session. */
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
int c(const void*a,const void*b){double x=*(double*)a,y=*(double*)b;return x<y?-1:x>y;}
int main(int argc,char**argv){double gap=atof(argv[1])*1e-6; int busy=atoi(argv[2]);pthread_t w;pthread_create(&w,0,worker,0);usleep(1000);
 double lat[500],sys[500]; int N=atoi(argv[3]);
 for(int r=0;r<N;r++){ if(busy){double e=now()+gap;while(now()<e);} else usleep((int)(gap*1e6));
  double t0=now();__atomic_store_n(&posted,1,__ATOMIC_SEQ_CST);__atomic_add_fetch(&seq,1,__ATOMIC_SEQ_CST);
  if(__atomic_load_n(&sleeping,__ATOMIC_SEQ_CST))syscall(SYS_futex,&seq,FUTEX_WAKE_PRIVATE,1,0,0,0);
  double t1=now();
  while(__atomic_load_n(&posted,__ATOMIC_ACQUIRE));lat[r]=t_claim-t0;sys[r]=t1-t0;}
 qsort(lat,N,8,c);qsort(sys,N,8,c);
 printf("gap %g us %s: helper runs after median %.1f us p90 %.1f; waker's syscall median %.1f p90 %.1f\n",gap*1e6,busy?"busy":"sleep",lat[N/2]*1e6,lat[N*9/10]*1e6,sys[N/2]*1e6,sys[N*9/10]*1e6);}
