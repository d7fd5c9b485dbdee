// One core's FMA throughput: eight independent chains of fused multiply-adds (benchmarks/cores/run.sh).
#include <immintrin.h>
#include <stdio.h>
#include <time.h>
int main(){ __m512 a[8]; for(int i=0;i<8;i++) a[i]=_mm512_set1_ps(1.0f+i*1e-7f);
 const __m512 m=_mm512_set1_ps(0.9999999f), c=_mm512_set1_ps(1e-7f);
 struct timespec t0,t1; clock_gettime(CLOCK_MONOTONIC,&t0);
 for(long k=0;k<400000000L;k++){ for(int i=0;i<8;i++) a[i]=_mm512_fmadd_ps(a[i],m,c);}
 clock_gettime(CLOCK_MONOTONIC,&t1); float s=0; for(int i=0;i<8;i++) s+=_mm512_reduce_add_ps(a[i]);
 printf("%.3f s (%g)\n",(t1.tv_sec-t0.tv_sec)+1e-9*(t1.tv_nsec-t0.tv_nsec),s); }
