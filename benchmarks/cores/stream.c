// One core's memory stream: b += a * c over two 256 MB arrays, 20 passes (benchmarks/cores/run.sh).
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
int main(){ size_t n=64<<20; float*a=malloc(n*4),*b=malloc(n*4); memset(a,1,n*4); memset(b,0,n*4);
 struct timespec t0,t1; clock_gettime(CLOCK_MONOTONIC,&t0);
 for(int r=0;r<20;r++) for(size_t i=0;i<n;i++) b[i]+=a[i]*1.0001f;
 clock_gettime(CLOCK_MONOTONIC,&t1); printf("%.3f s %g GB/s\n",(t1.tv_sec-t0.tv_sec)+1e-9*(t1.tv_nsec-t0.tv_nsec), 20.0*n*12/1e9/((t1.tv_sec-t0.tv_sec)+1e-9*(t1.tv_nsec-t0.tv_nsec))); return b[5]>0?0:1;}
